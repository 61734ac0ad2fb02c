#pragma once
// The gRPC services of the model server (callback API).

#include "context.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "slamcast/v1/explore.grpc.pb.h"
#include "slamcast/v1/ingest.grpc.pb.h"
#include "streams.h"

namespace slamcast::model_server {

class ExploreService final : public v1::Explore::CallbackService {
 public:
  explicit ExploreService(ServiceContext& context) : context_(context) {}
  grpc::ServerBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* Stream(grpc::CallbackServerContext* ctx) override;
  rpc::StreamRegistry<ExploreStream>& streams() { return streams_; }

 private:
  ServiceContext& context_;
  rpc::StreamRegistry<ExploreStream> streams_;
};

class IngestService final : public v1::Ingest::CallbackService {
 public:
  explicit IngestService(ServiceContext& context) : context_(context) {}
  grpc::ServerBidiReactor<v1::IngestRequest, v1::IngestResponse>* Stream(grpc::CallbackServerContext* ctx) override;
  // ingest.proto, step 8.
  grpc::ServerUnaryReactor* FindScene(grpc::CallbackServerContext* ctx, const v1::FindSceneRequest* request,
                                      v1::FindSceneResponse* response) override;
  grpc::ServerUnaryReactor* AnnounceHandoffs(grpc::CallbackServerContext* ctx, const v1::AnnounceHandoffsRequest* request,
                                             v1::AnnounceHandoffsResponse* response) override;
  rpc::StreamRegistry<IngestStream>& streams() { return streams_; }

 private:
  ServiceContext& context_;
  rpc::StreamRegistry<IngestStream> streams_;
};

class AdminService final : public v1::Admin::CallbackService {
 public:
  explicit AdminService(ServiceContext& context) : context_(context) {}
  grpc::ServerUnaryReactor* ListScenes(grpc::CallbackServerContext* ctx, const v1::ListScenesRequest* request,
                                       v1::ListScenesResponse* response) override;
  grpc::ServerUnaryReactor* GetScene(grpc::CallbackServerContext* ctx, const v1::GetSceneRequest* request,
                                     v1::SceneInfo* response) override;
  grpc::ServerWriteReactor<v1::BlockBatch>* ExportScene(grpc::CallbackServerContext* ctx,
                                                        const v1::ExportSceneRequest* request) override;

 private:
  ServiceContext& context_;
};

}  // namespace slamcast::model_server

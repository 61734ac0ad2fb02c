#pragma once
// slamcast.v1.Admin through the gateway, for tokens of role admin only. GetScene and ExportScene
// name a scene and are relayed like Explore streams to the model server that owns it; ListScenes
// asks every model-server replica and answers with the scenes the token covers (all of them for
// a "*" token). Admin is served through the generic service (a relay of any call shape), so the
// gateway needs no per-method code for unary and server-streaming calls; every other method no
// service claims is UNIMPLEMENTED.

#include <grpcpp/generic/async_generic_service.h>

#include "relay.h"
#include "slamcast/rpc/stream.h"

namespace slamcast::gateway {

class AdminService : public grpc::CallbackGenericService {
 public:
  AdminService(const RelayedService* relayed, const RelaySettings* settings, rpc::StreamRegistry<RelayStream>* streams)
      : relayed_(relayed), settings_(settings), streams_(streams) {}

  grpc::ServerGenericBidiReactor* CreateReactor(grpc::GenericCallbackServerContext* context) override;

 private:
  const RelayedService* relayed_;
  const RelaySettings* settings_;
  rpc::StreamRegistry<RelayStream>* streams_;
};

}  // namespace slamcast::gateway

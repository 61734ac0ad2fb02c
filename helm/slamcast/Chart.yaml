apiVersion: v2
name: slamcast
description: >-
  Live 3D telepresence: a stateless gRPC gateway, stateful model servers (one owner per
  scene, sharded by consistent hashing) and GPU reconstruction services.
type: application
version: 0.1.0
appVersion: "0.1.0"
kubeVersion: ">=1.27.0-0"
keywords: [telepresence, 3d-reconstruction, grpc, gpu]

# Default values of the slamcast chart. Every service flag can be set through
# `extraEnv` as SLAMCAST_<FLAG> (see docs/services.md for the full list).

image:
  # Registry and tag of the images built from docker/Dockerfile.
  registry: docker.io/slamcast
  tag: "0.1.0"
  pullPolicy: IfNotPresent
imagePullSecrets: []

# Bearer tokens of clients are HMAC-SHA256 signed with this secret.
tokenSecret:
  # Name of an existing Secret with key `token-secret`; when empty the chart
  # creates one from `value` (which must then be set: helm install --set tokenSecret.value=...).
  existingSecret: ""
  value: ""

logLevel: info
# Seconds a server drains running streams on SIGTERM before it stops.
drainTimeoutSeconds: 30

gateway:
  replicas: 2
  port: 50051
  metricsPort: 9101
  # Per-client limits.
  maxMessageBytes: 67108864
  maxRequestsPerSecond: 200
  # Optional TLS: name of a kubernetes.io/tls Secret mounted at /etc/slamcast/tls.
  tlsSecret: ""
  service:
    type: LoadBalancer
    annotations: {}
  ingress:
    # gRPC ingress (e.g. ingress-nginx with backend-protocol GRPC).
    enabled: false
    className: nginx
    host: slamcast.example.com
    tlsSecret: ""
    annotations:
      nginx.ingress.kubernetes.io/backend-protocol: GRPC
  autoscaling:
    enabled: true
    minReplicas: 2
    maxReplicas: 10
    targetCPUUtilizationPercentage: 70
  resources:
    requests: {cpu: 500m, memory: 256Mi}
    limits: {memory: 1Gi}
  nodeSelector: {}
  tolerations: []
  affinity: {}

modelServer:
  # Scenes are sharded over the replicas by consistent hashing on their stable pod
  # names; changing the count moves some scenes to other replicas (docs/deploy.md).
  replicas: 2
  port: 50052
  metricsPort: 9102
  sessionTtlSeconds: 600
  snapshotIntervalSeconds: 60
  codec: compact
  persistence:
    size: 20Gi
    storageClassName: ""
  podDisruptionBudget:
    maxUnavailable: 1
  resources:
    requests: {cpu: "2", memory: 4Gi}
    limits: {memory: 16Gi}
  nodeSelector: {}
  tolerations: []
  affinity: {}

reconstruction:
  replicas: 1
  port: 50053
  metricsPort: 9103
  # auto: CUDA when a GPU is visible; cpu; cuda.
  device: cuda
  voxelSize: 0.005
  packageBlocks: 512
  # GPUs per pod; capture sessions are spread over all GPUs a pod sees.
  gpus: 1
  runtimeClassName: nvidia
  nodeSelector:
    nvidia.com/gpu.present: "true"
  tolerations:
    - key: nvidia.com/gpu
      operator: Exists
      effect: NoSchedule
  resources:
    requests: {cpu: "4", memory: 8Gi}
    limits: {memory: 32Gi}
  affinity: {}

metrics:
  serviceMonitor:
    # Creates ServiceMonitors for the Prometheus operator.
    enabled: false
    interval: 15s
    labels: {}

# Extra environment variables for all services (name/value pairs).
extraEnv: []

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
# DNS suffix of the cluster's services (<service>.<namespace>.svc.<clusterDomain>).
clusterDomain: cluster.local
# Seconds a server drains running streams on SIGTERM before it stops.
drainTimeoutSeconds: 30

gateway:
  replicas: 2
  port: 50051
  metricsPort: 9101
  # Per-client limits.
  maxMessageBytes: 67108864
  maxRequestsPerSecond: 200
  # Optional TLS of the public endpoint: name of a kubernetes.io/tls Secret mounted at
  # /etc/slamcast/tls (clients are not asked for certificates; they send bearer tokens).
  tlsSecret: ""
  # With tlsSecret, the probes connect with TLS and check the certificate against this name
  # (empty: gateway.ingress.host) and the Secret's key `tlsProbeCa` (empty: the system roots).
  tlsServerName: ""
  tlsProbeCa: ca.crt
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
  # Replicas in that ring (0: all of them). To scale in, first lower this to the new
  # count: the replicas left out hand every scene to its owner; then lower `replicas`.
  ringReplicas: 0
  # Handoffs of the scenes a replica holds but no longer owns (after a ring change):
  # how often each replica looks, its bandwidth for them (0: no limit), and how long
  # an interrupted arrival keeps viewers waiting before the scene is served as it is.
  handoff:
    intervalSeconds: 5
    maxBytesPerSecond: 0
    arrivalTimeoutSeconds: 120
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

# Mutual TLS between the services inside the cluster (docs/deploy.md, "Internal TLS"): the model
# servers and reconstruction replicas serve TLS and ask every client for a certificate of the
# internal CA; the gateway and the reconstruction present their certificates; the probes present
# the healthcheck certificate. Certificates are re-read while running, so renewals need no restart.
internalTls:
  enabled: false
  # How often the services re-read the mounted files (a duration: 30s, 5m; 0 = once at start).
  reloadInterval: 60s
  # kubernetes.io/tls Secrets with tls.crt, tls.key and ca.crt (the internal CA), one per
  # identity; empty: <release>-<service>-tls (the names certManager.enabled creates).
  secrets:
    gateway: ""
    modelServer: ""
    reconstruction: ""
    healthcheck: ""
  # Creates a cert-manager Certificate per identity (needs cert-manager's CRDs).
  certManager:
    enabled: false
    # Issuer that signs them; empty name: the chart makes a self-signed CA (a Certificate
    # <release>-internal-ca) and a CA Issuer of the same name.
    issuerRef:
      name: ""
      kind: Issuer
      group: cert-manager.io
    duration: 2160h
    renewBefore: 360h
    caDuration: 87600h
    privateKey:
      algorithm: ECDSA
      size: 256
  # Further --tls-client-allow rules ([SCOPE=]PATTERN, docs/services.md) per server, added to the
  # chart's: a model server admits Ingest only from the reconstruction and the other model servers
  # (handoffs) and everything else only from the gateway; a reconstruction replica admits only the
  # gateway.
  clientAllow:
    modelServer: []
    reconstruction: []

# Extra environment variables for all services (name/value pairs).
extraEnv: []

{{- $name := printf "%s-model-server" (include "slamcast.fullname" .) -}}
{{- $sel := dict "root" . "component" "model-server" -}}
{{- $tls := dict "root" . "identity" "model-server" "probe" true -}}
{{- $probe := dict "root" . "port" .Values.modelServer.port "mtls" .Values.internalTls.enabled "serverName" (include "slamcast.internalTls.identity" $tls) -}}
# Headless service: gives every replica a stable DNS name, which the gateway
# hashes scene ids over.
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}-headless
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: model-server
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    {{- include "slamcast.selector" $sel | nindent 4 }}
  ports:
    - {name: grpc, port: {{ .Values.modelServer.port }}, targetPort: grpc, appProtocol: grpc}
    - {name: metrics, port: {{ .Values.modelServer.metricsPort }}, targetPort: metrics}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: model-server
spec:
  serviceName: {{ $name }}-headless
  replicas: {{ .Values.modelServer.replicas }}
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      {{- include "slamcast.selector" $sel | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "slamcast.selector" $sel | nindent 8 }}
    spec:
      {{- with .Values.imagePullSecrets }}
      imagePullSecrets:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      terminationGracePeriodSeconds: {{ add .Values.drainTimeoutSeconds 15 }}
      containers:
        - name: model-server
          image: {{ include "slamcast.image" (dict "root" . "name" "model-server") }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          env:
            {{- include "slamcast.commonEnv" . | nindent 12 }}
            - name: SLAMCAST_LISTEN
              value: "0.0.0.0:{{ .Values.modelServer.port }}"
            - name: SLAMCAST_METRICS_LISTEN
              value: "0.0.0.0:{{ .Values.modelServer.metricsPort }}"
            - name: SLAMCAST_MODEL_DATA_DIR
              value: /var/lib/slamcast/data
            - name: SLAMCAST_SESSION_TTL
              value: {{ .Values.modelServer.sessionTtlSeconds | int64 | quote }}
            - name: SLAMCAST_SNAPSHOT_INTERVAL
              value: {{ .Values.modelServer.snapshotIntervalSeconds | int64 | quote }}
            - name: SLAMCAST_CODEC
              value: {{ .Values.modelServer.codec | quote }}
            # Handoffs: the ring the gateway and the reconstruction route by, and this pod's
            # entry in it (its stable name).
            - name: POD_NAME
              valueFrom:
                fieldRef: {fieldPath: metadata.name}
            - name: SLAMCAST_PEERS
              value: {{ include "slamcast.modelServerAddresses" . | quote }}
            - name: SLAMCAST_ADVERTISE_ADDRESS
              value: "$(POD_NAME).{{ $name }}-headless.{{ .Release.Namespace }}.svc.{{ .Values.clusterDomain }}:{{ .Values.modelServer.port }}"
            - name: SLAMCAST_HANDOFF_INTERVAL
              value: {{ .Values.modelServer.handoff.intervalSeconds | int64 | quote }}
            - name: SLAMCAST_HANDOFF_MAX_BYTES_PER_SECOND
              value: {{ .Values.modelServer.handoff.maxBytesPerSecond | int64 | quote }}
            - name: SLAMCAST_HANDOFF_ARRIVAL_TIMEOUT
              value: {{ .Values.modelServer.handoff.arrivalTimeoutSeconds | int64 | quote }}
            {{- if .Values.internalTls.enabled }}
            {{- $allow := list (printf "slamcast.v1.Ingest=dns:%s" (include "slamcast.internalTls.identity" (dict "root" . "identity" "reconstruction")))
                               (printf "slamcast.v1.Ingest=dns:%s" (include "slamcast.internalTls.identity" (dict "root" . "identity" "model-server")))
                               (printf "dns:%s" (include "slamcast.internalTls.identity" (dict "root" . "identity" "gateway"))) }}
            {{- include "slamcast.internalTls.serverEnv" (dict "root" . "allow" (concat $allow .Values.internalTls.clientAllow.modelServer)) | nindent 12 }}
            {{- /* Handoffs dial the other replicas by pod name, which their certificate lists; the
                   model-server certificate (client auth too) is the client's. */}}
            {{- include "slamcast.internalTls.clientEnv" (dict "prefix" "SLAMCAST_PEER_TLS") | nindent 12 }}
            {{- end }}
          ports:
            - {name: grpc, containerPort: {{ .Values.modelServer.port }}}
            - {name: metrics, containerPort: {{ .Values.modelServer.metricsPort }}}
          startupProbe:
            # Recovery replays the block log; give large scenes time.
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 5
            failureThreshold: 120
          readinessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 5
          livenessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 10
            failureThreshold: 6
          {{- include "slamcast.lifecycle" . | nindent 10 }}
          resources:
            {{- toYaml .Values.modelServer.resources | nindent 12 }}
          volumeMounts:
            - {name: data, mountPath: /var/lib/slamcast/data}
            {{- if .Values.internalTls.enabled }}
            {{- include "slamcast.internalTls.volumeMounts" $tls | nindent 12 }}
            {{- end }}
      {{- if .Values.internalTls.enabled }}
      volumes:
        {{- include "slamcast.internalTls.volumes" $tls | nindent 8 }}
      {{- end }}
      {{- with .Values.modelServer.nodeSelector }}
      nodeSelector:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.modelServer.tolerations }}
      tolerations:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.modelServer.affinity }}
      affinity:
        {{- toYaml . | nindent 8 }}
      {{- end }}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        {{- if .Values.modelServer.persistence.storageClassName }}
        storageClassName: {{ .Values.modelServer.persistence.storageClassName }}
        {{- end }}
        resources:
          requests:
            storage: {{ .Values.modelServer.persistence.size }}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
spec:
  maxUnavailable: {{ .Values.modelServer.podDisruptionBudget.maxUnavailable }}
  selector:
    matchLabels:
      {{- include "slamcast.selector" $sel | nindent 6 }}

{{- $name := printf "%s-reconstruction" (include "slamcast.fullname" .) -}}
{{- $sel := dict "root" . "component" "reconstruction" -}}
{{- $tls := dict "root" . "identity" "reconstruction" "probe" true -}}
{{- $probe := dict "root" . "port" .Values.reconstruction.port "mtls" .Values.internalTls.enabled "serverName" (include "slamcast.internalTls.identity" $tls) -}}
# Headless: the gateway resolves all pod addresses and hashes capture scenes over them.
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}-headless
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: reconstruction
spec:
  clusterIP: None
  selector:
    {{- include "slamcast.selector" $sel | nindent 4 }}
  ports:
    - {name: grpc, port: {{ .Values.reconstruction.port }}, targetPort: grpc, appProtocol: grpc}
    - {name: metrics, port: {{ .Values.reconstruction.metricsPort }}, targetPort: metrics}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: reconstruction
spec:
  replicas: {{ .Values.reconstruction.replicas }}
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
      {{- if .Values.reconstruction.runtimeClassName }}
      runtimeClassName: {{ .Values.reconstruction.runtimeClassName }}
      {{- end }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      terminationGracePeriodSeconds: {{ add .Values.drainTimeoutSeconds 15 }}
      containers:
        - name: reconstruction
          image: {{ include "slamcast.image" (dict "root" . "name" "reconstruction") }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          env:
            {{- include "slamcast.commonEnv" . | nindent 12 }}
            - name: SLAMCAST_LISTEN
              value: "0.0.0.0:{{ .Values.reconstruction.port }}"
            - name: SLAMCAST_METRICS_LISTEN
              value: "0.0.0.0:{{ .Values.reconstruction.metricsPort }}"
            - name: SLAMCAST_MODEL_SERVER
              value: {{ include "slamcast.modelServerAddresses" . | quote }}
            - name: SLAMCAST_DEVICE
              value: {{ .Values.reconstruction.device | quote }}
            - name: SLAMCAST_VOXEL_SIZE
              value: {{ .Values.reconstruction.voxelSize | quote }}
            - name: SLAMCAST_PACKAGE_BLOCKS
              value: {{ .Values.reconstruction.packageBlocks | int64 | quote }}
            {{- if .Values.internalTls.enabled }}
            {{- $allow := list (printf "dns:%s" (include "slamcast.internalTls.identity" (dict "root" . "identity" "gateway"))) }}
            {{- include "slamcast.internalTls.serverEnv" (dict "root" . "allow" (concat $allow .Values.internalTls.clientAllow.reconstruction)) | nindent 12 }}
            {{- /* The Ingest uplink dials the model servers' pod names, which their certificate lists. */}}
            {{- include "slamcast.internalTls.clientEnv" (dict "prefix" "SLAMCAST_MODEL_SERVER_TLS") | nindent 12 }}
            {{- end }}
          ports:
            - {name: grpc, containerPort: {{ .Values.reconstruction.port }}}
            - {name: metrics, containerPort: {{ .Values.reconstruction.metricsPort }}}
          readinessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 5
          livenessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 10
            failureThreshold: 6
          {{- include "slamcast.lifecycle" . | nindent 10 }}
          resources:
            requests:
              {{- toYaml .Values.reconstruction.resources.requests | nindent 14 }}
              {{- if gt (int .Values.reconstruction.gpus) 0 }}
              nvidia.com/gpu: {{ .Values.reconstruction.gpus }}
              {{- end }}
            limits:
              {{- toYaml .Values.reconstruction.resources.limits | nindent 14 }}
              {{- if gt (int .Values.reconstruction.gpus) 0 }}
              nvidia.com/gpu: {{ .Values.reconstruction.gpus }}
              {{- end }}
          {{- if .Values.internalTls.enabled }}
          volumeMounts:
            {{- include "slamcast.internalTls.volumeMounts" $tls | nindent 12 }}
          {{- end }}
      {{- if .Values.internalTls.enabled }}
      volumes:
        {{- include "slamcast.internalTls.volumes" $tls | nindent 8 }}
      {{- end }}
      {{- with .Values.reconstruction.nodeSelector }}
      nodeSelector:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.reconstruction.tolerations }}
      tolerations:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.reconstruction.affinity }}
      affinity:
        {{- toYaml . | nindent 8 }}
      {{- end }}

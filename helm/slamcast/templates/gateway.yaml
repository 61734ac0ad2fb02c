{{- $name := printf "%s-gateway" (include "slamcast.fullname" .) -}}
{{- $sel := dict "root" . "component" "gateway" -}}
{{- $tls := dict "root" . "identity" "gateway" "probe" false -}}
{{- $probe := dict "root" . "port" .Values.gateway.port "tls" (not (empty .Values.gateway.tlsSecret)) "serverName" (.Values.gateway.tlsServerName | default .Values.gateway.ingress.host) "ca" (ternary (printf "/etc/slamcast/tls/%s" .Values.gateway.tlsProbeCa) "" (not (empty .Values.gateway.tlsProbeCa))) -}}
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: gateway
spec:
  {{- if not .Values.gateway.autoscaling.enabled }}
  replicas: {{ .Values.gateway.replicas }}
  {{- end }}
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
      terminationGracePeriodSeconds: {{ add .Values.drainTimeoutSeconds 15 }}
      containers:
        - name: gateway
          image: {{ include "slamcast.image" (dict "root" . "name" "gateway") }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          env:
            {{- include "slamcast.commonEnv" . | nindent 12 }}
            - name: SLAMCAST_LISTEN
              value: "0.0.0.0:{{ .Values.gateway.port }}"
            - name: SLAMCAST_METRICS_LISTEN
              value: "0.0.0.0:{{ .Values.gateway.metricsPort }}"
            - name: SLAMCAST_MODEL_SERVER
              value: {{ include "slamcast.modelServerAddresses" . | quote }}
            - name: SLAMCAST_RECONSTRUCTION
              value: "dns:///{{ include "slamcast.fullname" . }}-reconstruction-headless.{{ .Release.Namespace }}.svc.cluster.local:{{ .Values.reconstruction.port }}"
            - name: SLAMCAST_RESOLVE_INTERVAL
              value: "10"
            - name: SLAMCAST_TOKEN_SECRET_FILE
              value: /etc/slamcast/token/token-secret
            - name: SLAMCAST_MAX_MESSAGE_BYTES
              value: {{ .Values.gateway.maxMessageBytes | int64 | quote }}
            - name: SLAMCAST_MAX_REQUESTS_PER_SECOND
              value: {{ .Values.gateway.maxRequestsPerSecond | quote }}
            {{- if .Values.gateway.tlsSecret }}
            - name: SLAMCAST_TLS_CERT
              value: /etc/slamcast/tls/tls.crt
            - name: SLAMCAST_TLS_KEY
              value: /etc/slamcast/tls/tls.key
            {{- end }}
            {{- if .Values.internalTls.enabled }}
            {{- /* Model servers are dialled by pod name (in their certificate); reconstruction
                   replicas by resolved IP, so their name is given. */}}
            {{- include "slamcast.internalTls.clientEnv" (dict "prefix" "SLAMCAST_MODEL_SERVER_TLS") | nindent 12 }}
            {{- include "slamcast.internalTls.clientEnv" (dict "prefix" "SLAMCAST_RECONSTRUCTION_TLS" "serverName" (include "slamcast.internalTls.identity" (dict "root" . "identity" "reconstruction"))) | nindent 12 }}
            {{- end }}
          ports:
            - {name: grpc, containerPort: {{ .Values.gateway.port }}}
            - {name: metrics, containerPort: {{ .Values.gateway.metricsPort }}}
          readinessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 5
          livenessProbe:
            {{- include "slamcast.probe" $probe | nindent 12 }}
            periodSeconds: 10
            failureThreshold: 6
          {{- include "slamcast.lifecycle" . | nindent 10 }}
          resources:
            {{- toYaml .Values.gateway.resources | nindent 12 }}
          volumeMounts:
            - {name: token, mountPath: /etc/slamcast/token, readOnly: true}
            {{- if .Values.gateway.tlsSecret }}
            - {name: tls, mountPath: /etc/slamcast/tls, readOnly: true}
            {{- end }}
            {{- if .Values.internalTls.enabled }}
            {{- include "slamcast.internalTls.volumeMounts" $tls | nindent 12 }}
            {{- end }}
      volumes:
        - name: token
          secret:
            secretName: {{ include "slamcast.tokenSecretName" . }}
        {{- if .Values.gateway.tlsSecret }}
        - name: tls
          secret:
            secretName: {{ .Values.gateway.tlsSecret }}
        {{- end }}
        {{- if .Values.internalTls.enabled }}
        {{- include "slamcast.internalTls.volumes" $tls | nindent 8 }}
        {{- end }}
      {{- with .Values.gateway.nodeSelector }}
      nodeSelector:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.gateway.tolerations }}
      tolerations:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.gateway.affinity }}
      affinity:
        {{- toYaml . | nindent 8 }}
      {{- end }}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
    app.kubernetes.io/component: gateway
  {{- with .Values.gateway.service.annotations }}
  annotations:
    {{- toYaml . | nindent 4 }}
  {{- end }}
spec:
  type: {{ .Values.gateway.service.type }}
  selector:
    {{- include "slamcast.selector" $sel | nindent 4 }}
  ports:
    - {name: grpc, port: {{ .Values.gateway.port }}, targetPort: grpc, appProtocol: grpc}
    - {name: metrics, port: {{ .Values.gateway.metricsPort }}, targetPort: metrics}
{{- if .Values.gateway.autoscaling.enabled }}
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: {{ $name }}
  minReplicas: {{ .Values.gateway.autoscaling.minReplicas }}
  maxReplicas: {{ .Values.gateway.autoscaling.maxReplicas }}
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: {{ .Values.gateway.autoscaling.targetCPUUtilizationPercentage }}
{{- end }}
{{- if .Values.gateway.ingress.enabled }}
---
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: {{ $name }}
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
  {{- with .Values.gateway.ingress.annotations }}
  annotations:
    {{- toYaml . | nindent 4 }}
  {{- end }}
spec:
  ingressClassName: {{ .Values.gateway.ingress.className }}
  {{- if .Values.gateway.ingress.tlsSecret }}
  tls:
    - hosts: [{{ .Values.gateway.ingress.host | quote }}]
      secretName: {{ .Values.gateway.ingress.tlsSecret }}
  {{- end }}
  rules:
    - host: {{ .Values.gateway.ingress.host | quote }}
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: {{ $name }}
                port:
                  name: grpc
{{- end }}

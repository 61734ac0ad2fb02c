{{- define "slamcast.fullname" -}}
{{- if contains .Chart.Name .Release.Name -}}
{{- .Release.Name | trunc 50 | trimSuffix "-" -}}
{{- else -}}
{{- printf "%s-%s" .Release.Name .Chart.Name | trunc 50 | trimSuffix "-" -}}
{{- end -}}
{{- end -}}

{{- define "slamcast.labels" -}}
app.kubernetes.io/name: {{ .Chart.Name }}
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/version: {{ .Chart.AppVersion | quote }}
app.kubernetes.io/managed-by: {{ .Release.Service }}
helm.sh/chart: {{ printf "%s-%s" .Chart.Name .Chart.Version }}
{{- end -}}

{{- define "slamcast.selector" -}}
app.kubernetes.io/name: {{ .root.Chart.Name }}
app.kubernetes.io/instance: {{ .root.Release.Name }}
app.kubernetes.io/component: {{ .component }}
{{- end -}}

{{- define "slamcast.image" -}}
{{ printf "%s/%s:%s" .root.Values.image.registry .name .root.Values.image.tag }}
{{- end -}}

{{- define "slamcast.tokenSecretName" -}}
{{- if .Values.tokenSecret.existingSecret -}}
{{ .Values.tokenSecret.existingSecret }}
{{- else -}}
{{ include "slamcast.fullname" . }}-token
{{- end -}}
{{- end -}}

{{/* The model-server ring: the stable addresses (StatefulSet pod DNS names) of the first
modelServer.ringReplicas replicas (all when 0). The gateway, the reconstruction and the model
servers themselves route by this one list. */}}
{{- define "slamcast.modelServerAddresses" -}}
{{- $name := printf "%s-model-server" (include "slamcast.fullname" .) -}}
{{- $ring := int .Values.modelServer.ringReplicas -}}
{{- if eq $ring 0 -}}{{- $ring = int .Values.modelServer.replicas -}}{{- end -}}
{{- if or (lt $ring 1) (gt $ring (int .Values.modelServer.replicas)) -}}
{{- fail "modelServer.ringReplicas must be between 1 and modelServer.replicas (0: all replicas)" -}}
{{- end -}}
{{- $list := list -}}
{{- range $i := until $ring -}}
{{- $list = append $list (printf "%s-%d.%s-headless.%s.svc.%s:%d" $name $i $name $.Release.Namespace $.Values.clusterDomain (int $.Values.modelServer.port)) -}}
{{- end -}}
{{ join "," $list }}
{{- end -}}

{{- define "slamcast.commonEnv" -}}
- name: SLAMCAST_LOG_LEVEL
  value: {{ .Values.logLevel | quote }}
- name: SLAMCAST_DRAIN_TIMEOUT
  value: {{ .Values.drainTimeoutSeconds | int64 | quote }}
{{- if .Values.internalTls.enabled }}
- name: SLAMCAST_TLS_RELOAD_INTERVAL
  value: {{ .Values.internalTls.reloadInterval | quote }}
{{- end }}
{{- with .Values.extraEnv }}
{{ toYaml . }}
{{- end }}
{{- end -}}

{{/* SIGTERM starts the drain; the short sleep lets endpoints drop the pod first. */}}
{{- define "slamcast.lifecycle" -}}
lifecycle:
  preStop:
    exec:
      command: ["/bin/sleep", "5"]
{{- end -}}


{{/* The DNS name of a service of this release: (dict "root" . "service" "gateway"). */}}
{{- define "slamcast.serviceFqdn" -}}
{{- printf "%s-%s.%s.svc.%s" (include "slamcast.fullname" .root) .service .root.Release.Namespace .root.Values.clusterDomain -}}
{{- end -}}

{{/*
Internal TLS. Each identity (gateway, model-server, reconstruction, healthcheck) has a
kubernetes.io/tls Secret with tls.crt, tls.key and ca.crt. Secrets are mounted as whole
directories: the kubelet swaps a secret volume's files atomically when the Secret changes and the
services re-read them (--tls-reload-interval); a subPath mount would never see a renewal.
*/}}
{{- define "slamcast.internalTls.dir" -}}/etc/slamcast/internal-tls{{- end -}}
{{- define "slamcast.healthcheckTls.dir" -}}/etc/slamcast/healthcheck-tls{{- end -}}

{{/* Secret of an identity: (dict "root" . "identity" "model-server"). */}}
{{- define "slamcast.internalTls.secretName" -}}
{{- $key := get (dict "gateway" "gateway" "model-server" "modelServer" "reconstruction" "reconstruction" "healthcheck" "healthcheck") .identity -}}
{{- $custom := index .root.Values.internalTls.secrets $key -}}
{{- if $custom -}}
{{ $custom }}
{{- else -}}
{{ include "slamcast.fullname" .root }}-{{ .identity }}-tls
{{- end -}}
{{- end -}}

{{/* The DNS name an identity's certificate is known by (its --tls-client-allow pattern). */}}
{{- define "slamcast.internalTls.identity" -}}
{{- $service := get (dict "gateway" "gateway" "model-server" "model-server-headless" "reconstruction" "reconstruction-headless" "healthcheck" "healthcheck") .identity -}}
{{- include "slamcast.serviceFqdn" (dict "root" .root "service" $service) -}}
{{- end -}}

{{/* DNS SANs of an identity's certificate: the short and qualified names of its service, and for
the model servers every pod name of the StatefulSet (the gateway and the reconstruction dial them). */}}
{{- define "slamcast.internalTls.dnsNames" -}}
{{- $root := .root -}}
{{- $fqdn := include "slamcast.internalTls.identity" . -}}
{{- $parts := splitList "." $fqdn -}}
- {{ index $parts 0 }}
- {{ index $parts 0 }}.{{ $root.Release.Namespace }}
- {{ index $parts 0 }}.{{ $root.Release.Namespace }}.svc
- {{ $fqdn }}
{{- if eq .identity "model-server" }}
- {{ printf "*.%s" $fqdn | quote }}
{{- $sts := printf "%s-model-server" (include "slamcast.fullname" $root) }}
{{- range $i := until (int $root.Values.modelServer.replicas) }}
- {{ $sts }}-{{ $i }}.{{ $fqdn }}
{{- end }}
{{- end }}
{{- end -}}

{{/* Server side of a service with internal TLS: its certificate, the internal CA for client
certificates and the identities it admits: (dict "root" . "allow" (list RULE...)). */}}
{{- define "slamcast.internalTls.serverEnv" -}}
- name: SLAMCAST_TLS_CERT
  value: {{ include "slamcast.internalTls.dir" . }}/tls.crt
- name: SLAMCAST_TLS_KEY
  value: {{ include "slamcast.internalTls.dir" . }}/tls.key
- name: SLAMCAST_TLS_CLIENT_CA
  value: {{ include "slamcast.internalTls.dir" . }}/ca.crt
- name: SLAMCAST_TLS_CLIENT_ALLOW
  value: {{ join "," .allow | quote }}
{{- end -}}

{{/* Client side towards one backend: (dict "prefix" "SLAMCAST_MODEL_SERVER_TLS" "serverName" ""). */}}
{{- define "slamcast.internalTls.clientEnv" -}}
- name: {{ .prefix }}_CA
  value: {{ include "slamcast.internalTls.dir" . }}/ca.crt
- name: {{ .prefix }}_CERT
  value: {{ include "slamcast.internalTls.dir" . }}/tls.crt
- name: {{ .prefix }}_KEY
  value: {{ include "slamcast.internalTls.dir" . }}/tls.key
{{- with .serverName }}
- name: {{ $.prefix }}_SERVER_NAME
  value: {{ . | quote }}
{{- end }}
{{- end -}}

{{/* Volume mounts and volumes of an identity's Secret (and the probes' certificate when probe). */}}
{{- define "slamcast.internalTls.volumeMounts" -}}
- {name: internal-tls, mountPath: {{ include "slamcast.internalTls.dir" . }}, readOnly: true}
{{- if .probe }}
- {name: healthcheck-tls, mountPath: {{ include "slamcast.healthcheckTls.dir" . }}, readOnly: true}
{{- end }}
{{- end -}}
{{- define "slamcast.internalTls.volumes" -}}
- name: internal-tls
  secret:
    secretName: {{ include "slamcast.internalTls.secretName" . }}
{{- if .probe }}
- name: healthcheck-tls
  secret:
    secretName: {{ include "slamcast.internalTls.secretName" (dict "root" .root "identity" "healthcheck") }}
{{- end }}
{{- end -}}

{{/* A probe's action. kubelet's own gRPC probe speaks plaintext only; a TLS server is probed
with slamcast-healthcheck, which presents the healthcheck certificate where the server asks
for one: (dict "root" . "port" 50052 "mtls" true "serverName" NAME "tls" false "ca" FILE). */}}
{{- define "slamcast.probe" -}}
{{- if not (or .mtls .tls) -}}
grpc: {port: {{ .port }}}
{{- else -}}
exec:
  command:
    - slamcast-healthcheck
    - --address
    - "127.0.0.1:{{ .port }}"
    - --timeout
    - 2s
    - --tls
    - --tls-server-name
    - {{ .serverName | quote }}
    {{- if .mtls }}
    - --tls-ca
    - {{ include "slamcast.healthcheckTls.dir" . }}/ca.crt
    - --tls-cert
    - {{ include "slamcast.healthcheckTls.dir" . }}/tls.crt
    - --tls-key
    - {{ include "slamcast.healthcheckTls.dir" . }}/tls.key
    {{- else if .ca }}
    - --tls-ca
    - {{ .ca }}
    {{- end }}
timeoutSeconds: 3
{{- end -}}
{{- end -}}

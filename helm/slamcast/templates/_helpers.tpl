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

{{/* The stable addresses of every model-server replica (StatefulSet pod DNS names). */}}
{{- define "slamcast.modelServerAddresses" -}}
{{- $name := printf "%s-model-server" (include "slamcast.fullname" .) -}}
{{- $list := list -}}
{{- range $i := until (int .Values.modelServer.replicas) -}}
{{- $list = append $list (printf "%s-%d.%s-headless.%s.svc.cluster.local:%d" $name $i $name $.Release.Namespace (int $.Values.modelServer.port)) -}}
{{- end -}}
{{ join "," $list }}
{{- end -}}

{{- define "slamcast.commonEnv" -}}
- name: SLAMCAST_LOG_LEVEL
  value: {{ .Values.logLevel | quote }}
- name: SLAMCAST_DRAIN_TIMEOUT
  value: {{ .Values.drainTimeoutSeconds | quote }}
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

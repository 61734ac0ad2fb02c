{{- if not .Values.tokenSecret.existingSecret }}
{{- $secret := required "set tokenSecret.value or tokenSecret.existingSecret" .Values.tokenSecret.value }}
{{- if lt (len $secret) 32 }}
{{- fail "tokenSecret.value must have at least 32 characters (the gateway refuses shorter secrets): head -c 32 /dev/urandom | base64" }}
{{- end }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ include "slamcast.fullname" . }}-token
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
type: Opaque
stringData:
  token-secret: {{ $secret | quote }}
{{- end }}

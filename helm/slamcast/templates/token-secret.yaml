{{- if not .Values.tokenSecret.existingSecret }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ include "slamcast.fullname" . }}-token
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
type: Opaque
stringData:
  token-secret: {{ required "set tokenSecret.value or tokenSecret.existingSecret" .Values.tokenSecret.value | quote }}
{{- end }}

{{- /* cert-manager Certificates of the internal identities (internalTls.certManager.enabled). */}}
{{- if and .Values.internalTls.enabled .Values.internalTls.certManager.enabled }}
{{- $cm := .Values.internalTls.certManager }}
{{- $fullname := include "slamcast.fullname" . }}
{{- $issuer := $cm.issuerRef }}
{{- if not $cm.issuerRef.name }}
{{- $issuer = dict "name" (printf "%s-internal-ca" $fullname) "kind" "Issuer" "group" "cert-manager.io" }}
# No issuer given: a self-signed root signs the internal CA, which signs the services.
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: {{ $fullname }}-selfsigned
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
spec:
  selfSigned: {}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: {{ $fullname }}-internal-ca
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
spec:
  isCA: true
  commonName: {{ $fullname }} internal CA
  secretName: {{ $fullname }}-internal-ca
  duration: {{ $cm.caDuration }}
  privateKey:
    algorithm: {{ $cm.privateKey.algorithm }}
    size: {{ $cm.privateKey.size }}
    # The CA keeps its key on renewal: certificates it signed stay valid until they are renewed.
    rotationPolicy: Never
  issuerRef:
    name: {{ $fullname }}-selfsigned
    kind: Issuer
    group: cert-manager.io
---
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: {{ $fullname }}-internal-ca
  labels:
    {{- include "slamcast.labels" . | nindent 4 }}
spec:
  ca:
    secretName: {{ $fullname }}-internal-ca
{{- end }}
{{- range $identity := list "gateway" "model-server" "reconstruction" "healthcheck" }}
{{- $id := dict "root" $ "identity" $identity }}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: {{ $fullname }}-{{ $identity }}
  labels:
    {{- include "slamcast.labels" $ | nindent 4 }}
    app.kubernetes.io/component: {{ $identity }}
spec:
  secretName: {{ include "slamcast.internalTls.secretName" $id }}
  commonName: {{ include "slamcast.internalTls.identity" $id }}
  dnsNames:
    {{- include "slamcast.internalTls.dnsNames" $id | nindent 4 }}
  duration: {{ $cm.duration }}
  renewBefore: {{ $cm.renewBefore }}
  privateKey:
    algorithm: {{ $cm.privateKey.algorithm }}
    size: {{ $cm.privateKey.size }}
    rotationPolicy: Always
  usages:
    - digital signature
    - key encipherment
    {{- if ne $identity "healthcheck" }}
    - server auth
    {{- end }}
    - client auth
  issuerRef:
    name: {{ $issuer.name }}
    kind: {{ $issuer.kind | default "Issuer" }}
    group: {{ $issuer.group | default "cert-manager.io" }}
{{- end }}
{{- end }}

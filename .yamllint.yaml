# yamllint configuration for the compose files, Prometheus/Grafana provisioning
# and the chart's static files (templates are Go templates, not YAML).
extends: default
rules:
  line-length: {max: 140}
  document-start: disable
  truthy: {allowed-values: ["true", "false"], check-keys: false}
  comments: {min-spaces-from-content: 1}
  braces: {max-spaces-inside: 1}
  brackets: {max-spaces-inside: 1}

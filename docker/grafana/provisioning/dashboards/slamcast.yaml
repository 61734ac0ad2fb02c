apiVersion: 1
providers:
  - name: slamcast
    folder: slamcast
    type: file
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards

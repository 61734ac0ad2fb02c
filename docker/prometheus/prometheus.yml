# Scrapes the /metrics endpoint of every slamcast service (docker/compose.yaml).
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: slamcast-gateway
    static_configs:
      - targets: ["gateway:9101"]
  - job_name: slamcast-model-server
    static_configs:
      - targets: ["model-server:9102"]
  - job_name: slamcast-reconstruction
    static_configs:
      - targets: ["reconstruction:9103"]

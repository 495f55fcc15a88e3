# Scrape config for cl4ad-server. Buffer gauges are computed at scrape time
# (O(N) per curriculum), so 15 s is plenty.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: cl4ad-server
    metrics_path: /metrics
    static_configs:
      - targets: ["127.0.0.1:9464"]

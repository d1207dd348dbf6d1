# Rendered by `grip deploy render`; edit the renderer, not this file.
# The Prometheus of the compose fleet's monitoring profile
# (MONITORING=1 deploy/fleet up): it scrapes the HTTP gateway and
# evaluates alerts.yml (a copy of services/grip/prometheus/alerts.yml).
global:
  scrape_interval: 5s
  scrape_timeout: 4s
  evaluation_interval: 5s
rule_files: ["/etc/prometheus/alerts.yml"]
scrape_configs:
  - job_name: "grip"
    # The samples' own fleet, service and instance labels win over the target's.
    honor_labels: true
    metrics_path: "/metrics"
    authorization:
      type: "Bearer"
      credentials_file: "/etc/grip/tls/gateway.token"
    static_configs:
      - targets: ["gateway:8000"]

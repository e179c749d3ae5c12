# Prometheus scrape configuration for the service (mounted by docker-compose.yml at /etc/prometheus).
# Scrape every API process on its own port (GET /metrics) and every contract worker on its metrics port
# (WORKER_METRICS_PORT, 9101 by default). Checked by `promtool check config` (tests/integration/test_ops.py).
global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: uam-api
    metrics_path: /metrics
    static_configs:
      - targets: ["api:8000"]
        labels:
          role: api

  - job_name: uam-worker
    metrics_path: /metrics
    # docker compose --scale worker=N: the service name resolves to every replica.
    dns_sd_configs:
      - names: ["worker"]
        type: A
        port: 9101
    # Workers on one host with WORKER_METRICS_PORT=0 write their targets here (METRICS_SD_DIR).
    file_sd_configs:
      - files: ["/etc/prometheus/targets/*.json"]
        refresh_interval: 30s
    relabel_configs:
      - target_label: role
        replacement: worker

# promtool test rules ops/prometheus/alerts_test.yml: each alert fires on the series that mean it, and
# stays quiet on healthy ones (tests/integration/test_ops.py runs it).
rule_files:
  - alerts.yml
evaluation_interval: 15s
tests:
  - interval: 15s
    input_series:
      - series: 'uam_contract_queue_oldest_age_seconds{job="uam-api",instance="api:8000"}'
        values: "0 30 60 400 415 430 445 460 475 490 505 520 535 550"
      - series: 'uam_operations{job="uam-api",instance="api:8000",state="Nonconforming"}'
        values: "0 0 1 1 1 1 1 1 1 1 1 1 1 1"
      - series: 'uam_operations{job="uam-api",instance="api:8000",state="Contingent"}'
        values: "0x13"
      - series: 'up{job="uam-worker",instance="worker:9101"}'
        values: "1 1 1 0 0 0 0 0 0 0 0 0 0 0"
      - series: 'uam_workers_alive{job="uam-api",instance="api:8000"}'
        values: "1x13"
      - series: 'uam_outbox_failed_total{job="uam-worker",instance="worker:9101"}'
        values: "0 0 0 0 0 2 2 2 2 2 2 2 2 2"
    alert_rule_test:
      - eval_time: 1m
        alertname: ContractQueueTooOld
        exp_alerts: []
      - eval_time: 3m15s
        alertname: ContractQueueTooOld
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations:
              summary: "The oldest queued contract job has waited 9m 10s"
              description: "Contract jobs are queued faster than the workers decide them (or no worker runs). Operations stay Planned; past WORKER_CONTRACT_TIMEOUT_S the janitor rejects them."
      - eval_time: 30s
        alertname: NonconformingFlights
        exp_alerts: []
      - eval_time: 2m
        alertname: NonconformingFlights
        exp_alerts:
          - exp_labels: {severity: critical}
            exp_annotations:
              summary: "1 flight(s) Nonconforming or Contingent"
              description: "A flight left its contract or stopped reporting telemetry. Its off-nominal volume is published; contact its operator (GET /events names the operation)."
      - eval_time: 2m
        alertname: WorkerDown
        exp_alerts:
          - exp_labels: {severity: critical, job: uam-worker, instance: "worker:9101"}
            exp_annotations:
              summary: "A contract worker stopped (scrape failed, or no worker heart-beating)"
              description: "No contracts are decided while no worker runs. Restart it; the janitor of any live worker retries the jobs of a dead one."
      - eval_time: 30s
        alertname: OutboxDeliveryFailures
        exp_alerts: []
      - eval_time: 2m
        alertname: OutboxDeliveryFailures
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations:
              summary: "2 F3548 notification(s) to peer USSs given up in 15 minutes"
              description: "A peer USS refused or never answered our notifications after every retry: its picture of our intents is stale. Check the worker log (notification ... failed for good) and the peer."

  - interval: 15s
    input_series:
      # 100 answers/s, 5 of them 500s: 5 % > 1 %
      - series: 'uam_http_request_duration_seconds_count{job="uam-api",status="200",route="/operations",method="POST"}'
        values: "0+1425x40"
      - series: 'uam_http_request_duration_seconds_count{job="uam-api",status="500",route="/operations",method="POST"}'
        values: "0+75x40"
      # lock waits: 10 a 15 s, every one between 1 and 2.5 s
      - series: 'uam_airspace_lock_wait_seconds_bucket{job="uam-api",use_case="operations.submit",le="1.0"}'
        values: "0x40"
      - series: 'uam_airspace_lock_wait_seconds_bucket{job="uam-api",use_case="operations.submit",le="2.5"}'
        values: "0+10x40"
      - series: 'uam_airspace_lock_wait_seconds_bucket{job="uam-api",use_case="operations.submit",le="+Inf"}'
        values: "0+10x40"
    alert_rule_test:
      - eval_time: 2m
        alertname: Http5xxRate
        exp_alerts: []
      - eval_time: 9m
        alertname: Http5xxRate
        exp_alerts:
          - exp_labels: {severity: critical}
            exp_annotations:
              summary: "5% of API answers are 5xx"
              description: "503: the database is unavailable (see uam_database_scrape_ok and /readyz); 500: a bug, logged with its request id (X-Request-ID) as \"unexpected error on ...\"."
      - eval_time: 9m
        alertname: AirspaceLockWaitHigh
        exp_alerts:
          - exp_labels: {severity: warning, use_case: operations.submit}
            exp_annotations:
              summary: "p95 airspace lock wait of operations.submit is 2.425s"
              description: "Writers queue for the airspace lock: POST /operations and contract commits slow down. See which use case holds it long (uam_airspace_lock_hold_seconds)."

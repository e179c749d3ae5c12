# Alert rules for the service (README, "Operating": what each means and what to do).
# Checked by `promtool check rules` (tests/integration/test_ops.py). Database figures (uam_operations,
# uam_contract_queue_*, uam_outbox_pending, uam_workers_alive) are reported by every API process with
# the same values: aggregate them with max.
groups:
  - name: uam-deconfliction
    rules:
      - alert: ContractQueueTooOld
        expr: max(uam_contract_queue_oldest_age_seconds) > 300
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "The oldest queued contract job has waited {{ $value | humanizeDuration }}"
          description: >-
            Contract jobs are queued faster than the workers decide them (or no worker runs).
            Operations stay Planned; past WORKER_CONTRACT_TIMEOUT_S the janitor rejects them.

      - alert: AirspaceLockWaitHigh
        expr: >-
          histogram_quantile(0.95, sum by (le, use_case) (rate(uam_airspace_lock_wait_seconds_bucket[5m])))
          > 1
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "p95 airspace lock wait of {{ $labels.use_case }} is {{ $value | humanizeDuration }}"
          description: >-
            Writers queue for the airspace lock: POST /operations and contract commits slow down.
            See which use case holds it long (uam_airspace_lock_hold_seconds).

      - alert: OutboxDeliveryFailures
        expr: sum(increase(uam_outbox_failed_total[15m])) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $value }} F3548 notification(s) to peer USSs given up in 15 minutes"
          description: >-
            A peer USS refused or never answered our notifications after every retry: its picture of
            our intents is stale. Check the worker log (notification ... failed for good) and the peer.

      - alert: NonconformingFlights
        expr: max(uam_operations{state=~"Nonconforming|Contingent"}) > 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "{{ $value }} flight(s) Nonconforming or Contingent"
          description: >-
            A flight left its contract or stopped reporting telemetry. Its off-nominal volume is
            published; contact its operator (GET /events names the operation).

      - alert: WorkerDown
        expr: up{job="uam-worker"} == 0 or max(uam_workers_alive) < 1
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "A contract worker stopped (scrape failed, or no worker heart-beating)"
          description: >-
            No contracts are decided while no worker runs. Restart it; the janitor of any live worker
            retries the jobs of a dead one.

      - alert: Http5xxRate
        expr: >-
          sum(rate(uam_http_request_duration_seconds_count{status=~"5.."}[5m]))
          / sum(rate(uam_http_request_duration_seconds_count[5m])) > 0.01
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "{{ $value | humanizePercentage }} of API answers are 5xx"
          description: >-
            503: the database is unavailable (see uam_database_scrape_ok and /readyz); 500: a bug,
            logged with its request id (X-Request-ID) as "unexpected error on ...".

# For users with Docker: one PostGIS, a one-shot migration (+ demo airspace), the API and workers.
#   docker compose up --build            (API on http://localhost:8000)
#   docker compose up --scale worker=3   (more contract workers)
#   Prometheus on http://localhost:9090 (ops/prometheus), Grafana on http://localhost:3000 (ops/grafana)
x-service: &service
  build: .
  image: uam-deconfliction:latest
  environment:
    DATABASE_URL: postgresql://postgres@postgis:5432/uam
    # development tokens from a shared local key (loud warning at start-up); production: AUTH_MODE=jwt
    # with AUTH_PUBLIC_KEY_FILE or AUTH_JWKS_FILE. Token: docker compose exec api python -m app token --subject alice
    AUTH_MODE: ${AUTH_MODE:-dev}
    AUTH_DEV_KEY_DIR: /var/cache/uam-keys
    WORKER_METRICS_HOST: 0.0.0.0  # the workers' /metrics on :9101 inside the compose network
  volumes:
    - devkeys:/var/cache/uam-keys
  restart: unless-stopped

services:
  postgis:
    image: postgis/postgis:15-3.4
    environment:
      POSTGRES_DB: uam
      POSTGRES_HOST_AUTH_METHOD: trust
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "postgres", "-d", "uam"]
      interval: 2s
      timeout: 3s
      retries: 30

  migrate:
    <<: *service
    restart: "no"
    command: >-
      sh -c "python -m app migrate &&
             python -m app import-airspace --if-empty ${AIRSPACE:-scenarios/demo-city.geojson}"
    depends_on:
      postgis:
        condition: service_healthy

  api:
    <<: *service
    command: ["python", "-m", "app", "serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully

  worker:
    <<: *service
    command: ["python", "-m", "app", "worker"]
    # on one host the API's answers come first: the workers' simulations take the CPU it leaves
    # (WORKER_NICE acts only inside the container; the weight below acts between containers)
    cpu_shares: 256
    cap_add: [SYS_NICE]  # WORKER_LOCK_NICE: the thread holding the airspace lock runs at nice 0
    depends_on:
      migrate:
        condition: service_completed_successfully

  prometheus:
    image: prom/prometheus:v2.53.0
    command: ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.retention.time=15d"]
    volumes:
      - ./ops/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./ops/prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
      - promdata:/prometheus
    ports:
      - "9090:9090"
    depends_on:
      - api
      - worker

  grafana:
    image: grafana/grafana:11.1.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./ops/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./ops/grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports:
      - "3000:3000"
    depends_on:
      - prometheus

volumes:
  devkeys:
  pgdata:
  promdata:

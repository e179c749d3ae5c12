# For users with Docker: one PostGIS, a one-shot migration (+ demo airspace), the API and workers.
#   docker compose up --build            (API on http://localhost:8000)
#   docker compose up --scale worker=3   (more contract workers)
x-service: &service
  build: .
  image: uam-deconfliction:latest
  environment:
    DATABASE_URL: postgresql://postgres@postgis:5432/uam
    # development tokens from a shared local key (loud warning at start-up); production: AUTH_MODE=jwt
    # with AUTH_PUBLIC_KEY_FILE or AUTH_JWKS_FILE. Token: docker compose exec api python -m app token --subject alice
    AUTH_MODE: ${AUTH_MODE:-dev}
    AUTH_DEV_KEY_DIR: /var/cache/uam-keys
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
    depends_on:
      migrate:
        condition: service_completed_successfully

volumes:
  devkeys:
  pgdata:

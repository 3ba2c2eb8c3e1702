# railquake on a cluster: PostgreSQL, Redis, a one-shot migration job, the API and Celery workers.
#   docker compose up -d --build --scale worker=4
#   docker compose run --rm api railquake token create alice      # prints a token once
# Everything is configured through the environment (RAILQUAKE_* variables, service/settings.py);
# override the defaults below with a .env file or your shell's environment.

x-railquake-env: &railquake-env
  RAILQUAKE_DATABASE_URL: postgresql+psycopg://${POSTGRES_USER:-railquake}:${POSTGRES_PASSWORD:-railquake}@postgres:5432/${POSTGRES_DB:-railquake}
  RAILQUAKE_BROKER_URL: redis://redis:6379/0
  RAILQUAKE_AUTO_UPGRADE: "false"
  RAILQUAKE_MAX_CASES_PER_STUDY: ${RAILQUAKE_MAX_CASES_PER_STUDY:-200000}

x-railquake-image: &railquake-image
  build: .
  image: railquake:latest

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-railquake}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-railquake}
      POSTGRES_DB: ${POSTGRES_DB:-railquake}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U $${POSTGRES_USER} -d $${POSTGRES_DB}"]
      interval: 5s
      timeout: 5s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 5s
      retries: 20

  migrate:
    <<: *railquake-image
    command: ["railquake", "db", "upgrade"]
    environment: *railquake-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    <<: *railquake-image
    command: ["railquake", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *railquake-env
    ports:
      - "${RAILQUAKE_API_PORT:-8000}:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]
      interval: 15s
      timeout: 5s
      start_period: 20s
      retries: 3
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    restart: unless-stopped

  worker:
    # No container_name and no ports: `--scale worker=N` starts N of these on the same queue.
    <<: *railquake-image
    command: ["railquake", "worker"]
    environment: *railquake-env
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    restart: unless-stopped

volumes:
  pgdata:
  redisdata:

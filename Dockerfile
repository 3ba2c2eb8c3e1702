# railquake image: the API (`railquake serve`), the Celery worker (`railquake worker`) and the
# migration job (`railquake db upgrade`) all run from this one image; docker-compose.yml picks the
# command. Configuration comes from RAILQUAKE_* environment variables (service/settings.py).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /app
COPY pyproject.toml README.md LICENSE ./
COPY solver ./solver
COPY worker ./worker
COPY service ./service
COPY migrations ./migrations
# the server stack: the API (service), Celery workers (celery), PostgreSQL (postgres)
RUN pip install '.[all]' && useradd --create-home --uid 10001 railquake
USER railquake

EXPOSE 8000
# (the API's health check is in docker-compose.yml: the worker and migrate containers serve no HTTP)
CMD ["railquake", "serve", "--host", "0.0.0.0", "--port", "8000"]

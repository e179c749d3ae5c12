# The service image: API, worker and migrations share it (the command differs).
FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends build-essential libgeos-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /srv/uam
COPY pyproject.toml ./
COPY app ./app
RUN pip install --no-cache-dir -e .
COPY alembic.ini ./
COPY migrations ./migrations
COPY scenarios ./scenarios
EXPOSE 8000 9101
CMD ["python", "-m", "app", "serve", "--host", "0.0.0.0", "--port", "8000"]

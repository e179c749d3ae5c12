# The service image: API, worker and migrations share it (the command differs).
FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends build-essential libgeos-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /srv/uam
COPY pyproject.toml ./
COPY app ./app
RUN pip install --no-cache-dir -e .
# compile the planner's numba kernels into the image's cache, so that no container compiles them at start
RUN python -c "from app.domain.planning.warmup import warm_kernels; assert warm_kernels()"
COPY alembic.ini ./
COPY migrations ./migrations
COPY scenarios ./scenarios
EXPOSE 8000 9101
CMD ["python", "-m", "app", "serve", "--host", "0.0.0.0", "--port", "8000"]

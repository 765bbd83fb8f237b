# Orchesis scaled out on one host: one `serve` (the API), two `work` processes (the jobs),
# PostgreSQL for the metadata and MinIO as the S3-compatible blob store. From the repository
# root:
#
#     docker compose -f deploy/compose.yaml up --build
#
# No Docker engine runs on the project's build machines: tests/api/deploy.rs parses this file
# and starts the same `orchesis` command lines against a real PostgreSQL on loopback, but the
# file itself has not been run with `docker compose` there. Change every password below.
name: orchesis

x-orchesis-env: &orchesis-env
  ORCHESIS_DATABASE_URL: postgres://orchesis:change-me@postgres:5432/orchesis
  ORCHESIS_BLOB_URL: s3://orchesis/blobs
  ORCHESIS_DATA_DIR: /var/lib/orchesis
  ORCHESIS_LOG: info
  # S3 credentials and endpoint, read the standard AWS way.
  AWS_ACCESS_KEY_ID: orchesis
  AWS_SECRET_ACCESS_KEY: change-me-too
  AWS_REGION: us-east-1
  AWS_ENDPOINT: http://minio:9000
  AWS_ALLOW_HTTP: "true"

services:
  postgres:
    image: postgres:17
    environment:
      POSTGRES_USER: orchesis
      POSTGRES_PASSWORD: change-me
      POSTGRES_DB: orchesis
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "orchesis", "-d", "orchesis"]
      interval: 5s
      retries: 20

  minio:
    image: quay.io/minio/minio
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: orchesis
      MINIO_ROOT_PASSWORD: change-me-too
    volumes:
      - blobs:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      retries: 20

  # Creates the bucket once; exits.
  minio-init:
    image: quay.io/minio/mc
    depends_on:
      minio:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set local http://minio:9000 orchesis change-me-too && mc mb --ignore-existing local/orchesis

  # The API. Jobs run in `work`; `serve` runs none itself, so API latency does not depend on
  # them. Every process runs pending migrations at start (safely, under sqlx's lock).
  serve:
    image: orchesis
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command: ["serve", "--listen", "0.0.0.0:8080", "--workers", "0"]
    environment: *orchesis-env
    ports:
      - "8080:8080"
    volumes:
      - serve-data:/var/lib/orchesis
    depends_on:
      postgres:
        condition: service_healthy
      minio-init:
        condition: service_completed_successfully
    restart: unless-stopped
    stop_grace_period: 40s

  # Workers: two processes, each running one worker per core it sees.
  work:
    image: orchesis
    command: ["work", "--job-lease-secs", "10"]
    environment: *orchesis-env
    deploy:
      replicas: 2
    depends_on:
      postgres:
        condition: service_healthy
      minio-init:
        condition: service_completed_successfully
      serve:
        condition: service_started
    restart: unless-stopped
    stop_grace_period: 40s

volumes:
  pgdata:
  blobs:
  serve-data:

# A local hub: PostgreSQL 15, an S3-compatible store (moto's server), a one-shot service that
# makes the bucket, and `tuohy hub` built from docker/hub.Dockerfile.
#   docker compose -f docker/compose.yaml up --build -d
#   docker compose -f docker/compose.yaml run --rm hub enrol --site SITE --station NAME
# The credentials below are for this trial set-up only. See docker/README.md.
name: tuohy-hub

x-s3-env: &s3-env
  AWS_ENDPOINT: http://s3:5000
  AWS_ACCESS_KEY_ID: tuohy-test
  AWS_SECRET_ACCESS_KEY: tuohy-test-secret
  AWS_REGION: us-east-1
  AWS_ALLOW_HTTP: "true"

services:
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: tuohy
      POSTGRES_PASSWORD: tuohy
      POSTGRES_DB: tuohy
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U tuohy -d tuohy -h 127.0.0.1"]
      interval: 5s
      timeout: 5s
      retries: 20
      start_period: 10s
    restart: unless-stopped

  # moto's S3 (MinIO's community edition is archived). It keeps objects in memory: a restart
  # loses the bucket and the recordings, so this is for trials; production points AWS_ENDPOINT
  # (or nothing, for AWS itself) at a real S3 service.
  s3:
    image: motoserver/moto:5.2.7
    healthcheck:
      test: ["CMD", "curl", "-fsS", "-o", "/dev/null", "http://127.0.0.1:5000/moto-api/data.json"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  # Makes the hub's bucket once s3 answers (boto3 is in moto's image), and exits.
  create-bucket:
    image: motoserver/moto:5.2.7
    depends_on:
      s3:
        condition: service_healthy
    environment:
      <<: *s3-env
      BUCKET: tuohy-hub
    entrypoint:
      - python3
      - -c
      - |
        import os, boto3, botocore
        s3 = boto3.client("s3", endpoint_url=os.environ["AWS_ENDPOINT"])
        bucket = os.environ["BUCKET"]
        try:
            s3.head_bucket(Bucket=bucket)
            print(f"bucket {bucket} is there")
        except botocore.exceptions.ClientError:
            s3.create_bucket(Bucket=bucket)
            print(f"bucket {bucket} created")
    restart: "no"

  hub:
    build:
      context: ..
      dockerfile: docker/hub.Dockerfile
    image: tuohy-hub:local
    # --plain: plain HTTP, for this local trial only, published on the loopback address alone.
    # In production a reverse proxy on the same host terminates TLS in front of --plain, or the
    # hub serves TLS itself: drop --plain and pass --tls-cert/--tls-key (the image's default CMD
    # reads /run/secrets/tuohy-hub/cert.pem and key.pem).
    command: ["--plain", "--listen", "0.0.0.0:8443", "--store", "s3://tuohy-hub/recordings"]
    environment:
      <<: *s3-env
      # Read by `tuohy hub` and by `tuohy hub enrol|rotate|revoke` (no --database needed).
      TUOHY_HUB_DATABASE: postgres://tuohy:tuohy@postgres:5432/tuohy
      RUST_LOG: info
    ports:
      - "127.0.0.1:8443:8443"
    depends_on:
      postgres:
        condition: service_healthy
      create-bucket:
        condition: service_completed_successfully
    restart: unless-stopped

volumes:
  pgdata:

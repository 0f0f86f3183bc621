# The hub's image: `tuohy hub`, the review service for many stations (PostgreSQL + object store).
#
# Build from the repository's root (the context is the whole tree, trimmed by .dockerignore):
#   docker build -f docker/hub.Dockerfile -t tuohy-hub .
# Run (TLS by default: mount the certificate and key where CMD expects them):
#   docker run -p 8443:8443 -e TUOHY_HUB_DATABASE=postgres://... \
#     -v /etc/tuohy-hub/tls:/run/secrets/tuohy-hub:ro tuohy-hub
# See docker/README.md and docker/compose.yaml.

ARG RUST_VERSION=1.95
ARG NODE_VERSION=20

# Node 20 and npm for the web app's build (Debian bookworm's own nodejs is 18).
FROM node:${NODE_VERSION}-bookworm-slim AS node

# ---- build: the web app (web/dist, embedded by rust-embed), then the release binary ----------
FROM rust:${RUST_VERSION}-bookworm AS build
COPY --from=node /usr/local/bin/node /usr/local/bin/node
COPY --from=node /usr/local/lib/node_modules /usr/local/lib/node_modules
RUN ln -s ../lib/node_modules/npm/bin/npm-cli.js /usr/local/bin/npm \
 && ln -s ../lib/node_modules/npm/bin/npx-cli.js /usr/local/bin/npx \
 && node --version && npm --version
# Browser tools must never download a browser (the build needs none).
ENV PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 PUPPETEER_SKIP_DOWNLOAD=1 \
    npm_config_update_notifier=false npm_config_fund=false npm_config_audit=false
WORKDIR /src

# The web app's dependencies first: this layer is rebuilt only when the lock file changes.
COPY web/package.json web/package-lock.json web/
RUN cd web && npm ci

# Then the sources; scripts/build-web type-checks and builds web/dist (its npm ci is skipped,
# node_modules being newer than the lock file).
COPY . .
RUN scripts/build-web

# The release binary; the registry and target/ are BuildKit caches, so the binary is copied out
# of target/ within the same step.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/usr/local/cargo/git \
    --mount=type=cache,target=/src/gateway/target \
    cd gateway \
 && cargo build --release --locked -p tuohy \
 && install -D -m 0755 target/release/tuohy /out/tuohy

# ---- runtime: the binary alone on bookworm-slim, as a non-root user ---------------------------
FROM debian:bookworm-slim AS runtime
# `ldd tuohy`: libc, libm, libgcc_s and the loader, all in the base image (rustls, no OpenSSL).
# ca-certificates is required: the S3 client (reqwest + rustls, the platform's verifier) loads the
# system's roots when it is built, and without any the hub stops at start with "the hub's object
# store: Generic HTTP client error: builder error", even for an http:// AWS_ENDPOINT.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/tuohy-hub \
      --shell /usr/sbin/nologin tuohy \
 && install -d -o tuohy -g tuohy -m 0750 /var/lib/tuohy-hub /var/lib/tuohy-hub/recordings
COPY --from=build /out/tuohy /usr/local/bin/tuohy

USER 10001:10001
WORKDIR /var/lib/tuohy-hub
# RUST_LOG filters the log (stderr); USER names the actor `tuohy hub enrol|rotate|revoke` records
# (cli:$USER): pass -e USER=<you> when enrolling. The database comes from TUOHY_HUB_DATABASE
# (postgres://USER:PASSWORD@HOST:PORT/DB) or --database; S3 from AWS_ENDPOINT, AWS_ACCESS_KEY_ID,
# AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ALLOW_HTTP.
ENV RUST_LOG=info USER=tuohy
# With the default --store (file:///var/lib/tuohy-hub/recordings) recordings land here.
VOLUME ["/var/lib/tuohy-hub"]
EXPOSE 8443
# A TCP connect to the listening port through bash's /dev/tcp (bash is in bookworm-slim; no curl
# or nc needed). It assumes the default --listen port 8443. The hub's own health route
# (/api/hub/v1/health) wants an HTTP client over TLS, for a load balancer in front.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8443"]
ENTRYPOINT ["tuohy", "hub"]
# TLS by default; `--plain` only behind a reverse proxy that terminates TLS (compose.yaml uses it
# for a local trial). `docker run IMAGE enrol --site S --station N` replaces this CMD.
CMD ["--listen", "0.0.0.0:8443", \
     "--tls-cert", "/run/secrets/tuohy-hub/cert.pem", \
     "--tls-key", "/run/secrets/tuohy-hub/key.pem"]

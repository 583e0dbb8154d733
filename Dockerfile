# syntax=docker/dockerfile:1
# anistitch service image: build in the Rust image, run on Debian slim as a
# non-root user with the data directory on a volume.
#   docker build -t anistitch .
#   docker run -p 8080:8080 -v anistitch-data:/data anistitch
# Conventional and untested here (no Docker engine on the build machine);
# the binary it runs, `anistitch serve`, is what the test suite exercises.

FROM rust:1.95-bookworm AS builder
WORKDIR /src
COPY . .
# Registry and target caches persist between builds (BuildKit); utoipa-
# swagger-ui uses its vendored Swagger UI, so nothing is downloaded from
# GitHub at build time.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin anistitch \
    && cp target/release/anistitch /usr/local/bin/anistitch \
    && strip /usr/local/bin/anistitch

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 10001 anistitch \
    && useradd --system --uid 10001 --gid anistitch --home-dir /data --shell /usr/sbin/nologin anistitch \
    && mkdir -p /data && chown anistitch:anistitch /data
COPY --from=builder /usr/local/bin/anistitch /usr/local/bin/anistitch
USER anistitch:anistitch
VOLUME ["/data"]
EXPOSE 8080
ENV RUST_LOG=info
HEALTHCHECK --interval=15s --timeout=3s --start-period=10s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/anistitch"]
CMD ["serve", "--bind", "0.0.0.0:8080", "--data", "/data", "--log-format", "json"]

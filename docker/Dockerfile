# Build: docker build -f docker/Dockerfile -t gearuq .
# The Rust version is at least the crates' `rust-version` (Cargo.toml); tests/toolchain.rs checks it.
FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock rustfmt.toml ./
# The workspace member (the numerics) must be present for the workspace to resolve.
COPY crates crates
COPY src src
COPY migrations migrations
COPY examples examples
# The dashboard's prebuilt assets, embedded by src/api/dashboard.rs (no npm in the image).
COPY web/dist web/dist
RUN cargo build --release --locked --bin gearuq

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /data gearuq && mkdir -p /data && chown gearuq /data
COPY --from=build /src/target/release/gearuq /usr/local/bin/gearuq
COPY examples /usr/share/gearuq/examples
USER gearuq
WORKDIR /data
ENV GEARUQ_ADDR=0.0.0.0:8080 \
    GEARUQ_DATABASE_URL=sqlite:///data/gearuq.db
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
STOPSIGNAL SIGTERM
ENTRYPOINT ["gearuq"]
CMD ["serve"]

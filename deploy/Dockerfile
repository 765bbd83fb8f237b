# syntax=docker/dockerfile:1
# The Orchesis image: a build stage with the Rust toolchain, and a small Debian runtime with
# ffmpeg and the one binary. Build from the repository root:
#
#     docker build -f deploy/Dockerfile -t orchesis .
#
# (No Docker engine runs on the project's build machines, so this file is checked by
# tests/api/deploy.rs — stages, copied paths, the command line — but not built there.)

FROM rust:1.95-slim-trixie AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY crates crates
COPY migrations migrations
COPY src src
COPY static static
# --locked: the image is built from exactly the committed Cargo.lock. The cache mounts keep
# the registry and target directory between builds; the binary is copied out of the mount.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin orchesis \
    && install -m 0755 target/release/orchesis /usr/local/bin/orchesis

FROM debian:trixie-slim
# ffmpeg for the video stages; ca-certificates for https webhooks and S3 over TLS.
RUN apt-get update \
    && apt-get install -y --no-install-recommends ffmpeg ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --user-group --home-dir /var/lib/orchesis --create-home orchesis
COPY --from=build /usr/local/bin/orchesis /usr/local/bin/orchesis
USER orchesis
WORKDIR /var/lib/orchesis
ENV ORCHESIS_DATA_DIR=/var/lib/orchesis
VOLUME ["/var/lib/orchesis"]
EXPOSE 8080
# SIGTERM lets requests in flight and running jobs finish (jobs within 20 s).
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/orchesis"]
# Inside a container the API must listen on all interfaces to be reachable at all.
CMD ["serve", "--listen", "0.0.0.0:8080"]

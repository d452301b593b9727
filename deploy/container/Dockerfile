# Telehaptic's three services in one image (the binary to run is the command). Not built or
# run on the development machine (no container runtime there): kept consistent with the
# systemd units by sharing deploy/configs/*.toml, installed under /etc/telehaptic.
#
#   docker build -f deploy/container/Dockerfile -t telehaptic .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked \
        -p station -p web-status -p relay -p router

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/telehaptic --create-home telehaptic
COPY --from=build /src/target/release/master-station /src/target/release/slave-station \
     /src/target/release/web-status /src/target/release/telehaptic-relay \
     /src/target/release/telehaptic-router /usr/local/bin/
COPY deploy/configs/ /etc/telehaptic/
COPY deploy/zenoh/*.json5 /etc/telehaptic/zenoh/
USER telehaptic
WORKDIR /var/lib/telehaptic

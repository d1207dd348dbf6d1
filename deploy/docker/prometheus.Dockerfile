# The monitoring profile's Prometheus: Debian's own build of it (the
# binary from the host's release's `prometheus` package, which
# deploy/debian-bin.sh unpacks), on the same base as the fleet's
# images; no network inside the build. Its configuration and alert rules
# are mounted (deploy/prometheus/, rendered by `grip deploy render`).
ARG BASE=debian:bookworm-slim
FROM ${BASE}
LABEL grip.image="1"
COPY prometheus promtool /usr/local/bin/
USER 10001:10001
STOPSIGNAL SIGTERM
ENTRYPOINT []

# The replicated registry's store (ETCD=N deploy/fleet up): Debian's own
# etcd (the binary from the host release's `etcd-server` package, which
# deploy/debian-bin.sh unpacks), on the same base as the fleet's images;
# no network inside the build. Its data directory is mounted
# (deploy/data/etcd-N); its flags come from `grip deploy render --etcd N`.
ARG BASE=debian:bookworm-slim
FROM ${BASE}
LABEL grip.image="1"
COPY etcd /usr/local/bin/
USER 10001:10001
STOPSIGNAL SIGTERM
ENTRYPOINT []

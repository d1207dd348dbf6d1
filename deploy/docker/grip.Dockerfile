# The Rust services (router, registry, ingest, estimator, planner), built on
# the host and copied in; no compiler and no network inside the build.
# BASE: any Debian of the host's release, e.g. debian:bookworm-slim where a
# registry can be reached, or the local image deploy/base-image.sh makes.
ARG BASE=debian:bookworm-slim
FROM ${BASE}
# images.sh removes the untagged ones a rebuild leaves behind, by this label.
LABEL grip.image="1"
COPY bin/ /usr/local/bin/
RUN mkdir -p /var/lib/grip
# Stop signal the services handle (flush, close the session).
STOPSIGNAL SIGTERM

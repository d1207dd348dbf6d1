# The Rust services (router, registry, ingest, estimator, planner), built on
# the host and copied in; no compiler and no network inside the build.
# BASE: any Debian of the host's release, e.g. debian:bookworm-slim where a
# registry can be reached, or the local image deploy/base-image.sh makes.
ARG BASE=debian:bookworm-slim
FROM ${BASE}
# images.sh removes the untagged ones a rebuild leaves behind, by this label.
LABEL grip.image="1"
COPY bin/ /usr/local/bin/
# Not root: a service broken into holds only its own key and no privilege.
# compose may run it as another unprivileged uid (deploy/fleet picks the
# host user's, so it can read that user's key files).
RUN useradd --system --uid 10001 --user-group --no-create-home --shell /usr/sbin/nologin grip \
 && mkdir -p /var/lib/grip && chown grip:grip /var/lib/grip
USER 10001:10001
# Stop signal the services handle (flush, close the session).
STOPSIGNAL SIGTERM

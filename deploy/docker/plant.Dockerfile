# The MuJoCo plant (grip-sim), from wheels downloaded on the host
# (pip wheel, see deploy/images.sh): the build itself needs no network.
# BASE needs python3 with venv: python:3.11-slim-bookworm, or the local
# image deploy/base-image.sh makes.
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}
# images.sh removes the untagged ones a rebuild leaves behind, by this label.
LABEL grip.image="1"
COPY wheels/ /tmp/wheels/
RUN python3 -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-index --no-cache-dir --find-links /tmp/wheels grip-sim \
 && rm -rf /tmp/wheels
COPY proto/ /opt/grip/proto/
# Not root (see grip.Dockerfile).
RUN useradd --system --uid 10001 --user-group --no-create-home --shell /usr/sbin/nologin grip
USER 10001:10001
ENV PATH=/opt/venv/bin:$PATH GRIP_PROTO=/opt/grip/proto PYTHONUNBUFFERED=1
STOPSIGNAL SIGTERM

# The mobman image: one image for every service (the compose command picks
# the service).
#
# By default (`docker compose up` / `docker-compose build` on a machine that
# reaches a registry and PyPI) it starts from the official Python image and
# installs the dependencies of pyproject.toml (runtime and [test]) into
# /opt/venv with pip: no script needed.
#
# Offline, deploy/build-images.sh builds it on the local dependency image
# instead, where /opt/venv is already there and nothing is pulled or downloaded:
#   mobman/base:bookworm  deploy/build-base-image.sh   (debootstrap + docker import)
#   mobman/deps:<hash>    deploy/build-deps-image.sh   (venv from deploy/wheelhouse)
#   this image            --build-arg BASE_IMAGE=mobman/deps:latest: the
#                         dependency step is skipped, the code goes on top in
#                         one layer, so a code change rebuilds in a few seconds.
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

# The same environment as deploy/Dockerfile.deps (identical in both bases).
ENV VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONPATH=/app \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    ZENOH_MODE=client \
    ZENOH_CONNECT=tcp/router:7447 \
    MOBMAN_ROBOT=mm1

# Dependencies from the registry, only when the base has none (the offline
# deps image has /opt/venv). Only pyproject.toml is copied first, so a code
# change does not invalidate this layer. The package itself is not installed:
# the code is on PYTHONPATH=/app and `mobman` is a two-line wrapper.
COPY pyproject.toml /tmp/mobman-pyproject.toml
RUN if [ ! -x /opt/venv/bin/python ]; then \
        python3 -m venv /opt/venv \
        && python3 -c "import tomllib; p = tomllib.load(open('/tmp/mobman-pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['test']))" > /tmp/requirements.txt \
        && pip install --no-cache-dir -r /tmp/requirements.txt \
        && rm /tmp/requirements.txt \
        && printf '#!/bin/sh\nexec python -m shared.cli "$@"\n' > /opt/venv/bin/mobman \
        && chmod 0755 /opt/venv/bin/mobman \
        && python -c "import zenoh, numpy, cv2, cvxpy, clarabel, matplotlib, msgpack, cryptography, pytest, hypothesis"; \
    fi

# The context is the project root filtered by .dockerignore (code, tests,
# deploy/zenoh, deploy/healthcheck.py; never .venv, runs or private keys).
COPY . /app/
WORKDIR /app
CMD ["mobman", "--help"]

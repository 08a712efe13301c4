# The mobman image: one image for every service (the compose command picks
# the service). Nothing is pulled or downloaded:
#   mobman/base:bookworm  deploy/build-base-image.sh   (debootstrap + docker import)
#   mobman/deps:<hash>    deploy/build-deps-image.sh   (venv from deploy/wheelhouse)
#   this image            code + configs + tests on top, in one layer, so a
#                         code change rebuilds in a few seconds.
# deploy/build-images.sh runs all three (each step skips when up to date).
ARG DEPS_IMAGE=mobman/deps:latest
FROM ${DEPS_IMAGE}

# The context is the project root filtered by .dockerignore (code, tests,
# deploy/zenoh, deploy/healthcheck.py; never .venv, runs or private keys).
COPY . /app/

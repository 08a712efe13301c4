#!/usr/bin/env bash
# Everything `docker-compose up` needs, offline, each step skipped when it is
# up to date: base image (debootstrap), wheelhouse (pip download), dependency
# image, then the mobman image itself (`docker-compose build`).
#
# Usage: deploy/build-images.sh        (from anywhere; needs root for debootstrap)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here/.."
"$here/build-base-image.sh"
"$here/build-wheelhouse.sh"
"$here/build-deps-image.sh"
if command -v docker-compose >/dev/null 2>&1; then
    docker-compose build
elif docker compose version >/dev/null 2>&1; then
    docker compose build
else
    echo "build-images: neither docker-compose nor docker compose found; building with docker build" >&2
    docker build -f deploy/Dockerfile -t "mobman:${MOBMAN_TAG:-latest}" .
fi

#!/usr/bin/env bash
# Everything `docker-compose up` needs, offline (with a registry, `docker compose
# up` builds deploy/Dockerfile on the official Python image by itself), each step
# skipped when it is up to date: base image (debootstrap), wheelhouse (pip download), dependency
# image, then the mobman image itself (code on top of the deps image).
#
# Usage: deploy/build-images.sh        (from anywhere; needs root for debootstrap)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here/.."
"$here/build-base-image.sh"
"$here/build-wheelhouse.sh"
"$here/build-deps-image.sh"
# One image for every service (docker-compose.yml builds it from the router
# service too; `docker build` here avoids compose building it once per service).
# Its base is the offline dependency image, not the registry's Python image
# (deploy/Dockerfile's default): nothing is pulled, the pip step is skipped.
tag="mobman:${MOBMAN_TAG:-latest}"
start=$(date +%s)
docker build --quiet --build-arg BASE_IMAGE=mobman/deps:latest -f deploy/Dockerfile -t "$tag" . >/dev/null
echo "build-images: $tag built in $(( $(date +%s) - start )) s"

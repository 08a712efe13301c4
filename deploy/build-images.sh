#!/usr/bin/env bash
# Everything `docker-compose up` needs, offline, each step skipped when it is
# up to date: base image (debootstrap), wheelhouse (pip download), dependency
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
tag="mobman:${MOBMAN_TAG:-latest}"
start=$(date +%s)
docker build --quiet -f deploy/Dockerfile -t "$tag" . >/dev/null
echo "build-images: $tag built in $(( $(date +%s) - start )) s"

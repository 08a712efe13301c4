#!/usr/bin/env bash
# Build mobman/deps:<hash>: the base image plus a venv with every dependency,
# installed from deploy/wheelhouse (deploy/build-wheelhouse.sh). The tag is a
# hash of wheelhouse/requirements.txt, so the image is rebuilt only when the
# dependencies change; mobman/deps:latest points at the current one.
#
# Usage: deploy/build-deps-image.sh [--force]
# Env:   MOBMAN_BASE_IMAGE (default mobman/base:bookworm)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
base="${MOBMAN_BASE_IMAGE:-mobman/base:bookworm}"
force=0
[[ "${1:-}" == "--force" ]] && force=1

requirements="$here/wheelhouse/requirements.txt"
if [[ ! -f "$here/wheelhouse/.complete" || ! -f "$requirements" ]]; then
    echo "build-deps-image: $here/wheelhouse is not complete; run deploy/build-wheelhouse.sh first" >&2
    exit 1
fi
if ! docker image inspect "$base" >/dev/null 2>&1; then
    echo "build-deps-image: base image $base is missing; run deploy/build-base-image.sh first" >&2
    exit 1
fi
hash="$( (cat "$requirements"; docker image inspect --format '{{.Id}}' "$base") | sha256sum | cut -c1-12)"
tag="mobman/deps:$hash"
if [[ $force -eq 0 ]] && docker image inspect "$tag" >/dev/null 2>&1; then
    echo "build-deps-image: $tag exists, skipping"
else
    start=$(date +%s)
    docker build --quiet --build-arg "BASE_IMAGE=$base" -f "$here/Dockerfile.deps" -t "$tag" "$here/wheelhouse" >/dev/null
    echo "build-deps-image: built $tag in $(( $(date +%s) - start )) s"
fi
docker tag "$tag" mobman/deps:latest

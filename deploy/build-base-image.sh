#!/usr/bin/env bash
# Build the base image mobman/base:bookworm without pulling anything:
# debootstrap a minimal Debian bookworm root file system (python3 + venv),
# then `docker import` it. Skips when the tag already exists (CI caching);
# --force rebuilds.
#
# Usage: deploy/build-base-image.sh [--force] [--tag NAME] [--mirror URL]
# Env:   MOBMAN_BASE_IMAGE (tag), MOBMAN_DEBIAN_MIRROR (mirror URL)
set -euo pipefail

tag="${MOBMAN_BASE_IMAGE:-mobman/base:bookworm}"
mirror="${MOBMAN_DEBIAN_MIRROR:-}"
force=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --force) force=1; shift ;;
        --tag) tag="$2"; shift 2 ;;
        --mirror) mirror="$2"; shift 2 ;;
        -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
        *) echo "build-base-image: unknown argument '$1'" >&2; exit 2 ;;
    esac
done

if [[ $force -eq 0 ]] && docker image inspect "$tag" >/dev/null 2>&1; then
    echo "build-base-image: $tag exists, skipping (use --force to rebuild)"
    exit 0
fi

# The mirror the host's apt already uses is the one that is reachable here.
if [[ -z "$mirror" ]]; then
    mirror="$(grep -hsE '^URIs:.*/debian/?$' /etc/apt/sources.list.d/*.sources 2>/dev/null \
        | awk '{print $2}' | head -n1 || true)"
fi
if [[ -z "$mirror" ]]; then
    mirror="$(grep -hsE '^deb .*/debian/? bookworm' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
        | awk '{print $2}' | head -n1 || true)"
fi
mirror="${mirror:-http://deb.debian.org/debian}"

if [[ $(id -u) -ne 0 ]]; then
    echo "build-base-image: debootstrap needs root" >&2
    exit 1
fi
if ! command -v debootstrap >/dev/null 2>&1; then
    # a fresh CI machine: the host's own Debian mirror has it
    if command -v apt-get >/dev/null 2>&1; then
        echo "build-base-image: installing debootstrap"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
    else
        echo "build-base-image: debootstrap is missing and there is no apt-get to install it" >&2
        exit 1
    fi
fi

workdir="$(mktemp -d /tmp/mobman-rootfs.XXXXXX)"
trap 'rm -rf "$workdir"' EXIT
rootfs="$workdir/rootfs"

echo "build-base-image: debootstrap bookworm from $mirror"
start=$(date +%s)
# minbase + only what the services need at run time: python3 with venv
# (ensurepip), ca-certificates for TLS examples, openssl for the ACL example
# certs, tini is not needed (compose uses `init: true`).
debootstrap --variant=minbase \
    --include=python3,python3-venv,ca-certificates,openssl \
    bookworm "$rootfs" "$mirror"

# Smaller image: no apt lists, caches, docs or man pages.
chroot "$rootfs" apt-get clean
rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin \
    "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* \
    "$rootfs"/tmp/* "$rootfs"/var/log/*.log
# Point apt at the same mirror if someone extends the image.
echo "deb $mirror bookworm main" > "$rootfs/etc/apt/sources.list"

echo "build-base-image: importing as $tag"
tar --numeric-owner -C "$rootfs" -c . | docker import \
    --change 'ENV LANG=C.UTF-8' \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["/bin/bash"]' \
    - "$tag"
docker run --rm "$tag" python3 -c 'import sys, venv; print("build-base-image: python", sys.version.split()[0])'
echo "build-base-image: done in $(( $(date +%s) - start )) s"

#!/usr/bin/env bash
# Make podman ready for `make docker-check` where no container registry is reachable (../shared/LIBRARY-NOTES.md
# "Containers"; issue 28 item 1).  Run as root; .ci/run calls it, and so can a developer:
#   1. podman's settings in /etc/containers/containers.conf: `default_ulimits` (without it `podman run` fails with
#      "error setting rlimit type 7" here) and the runc runtime (crun cannot create containers under cgroups in
#      hybrid mode);
#   2. the Dockerfile's base image (its FROM, today python:3.11-slim-bookworm), which cannot be pulled, made as a
#      stand-in: `debootstrap --variant=minbase` of the Debian suite the tag names, with python3, python3-venv and
#      python3-pip, this host's CA certificates and pip / apt configuration (so pip inside the build reaches the
#      package registry exactly as the host's pip does), then `podman import` under the FROM tag.
# Step 2 is skipped when that image exists already (`podman image exists`), so a second run takes a second.
# PODMAN_BASE_MIRROR overrides the Debian mirror (default: the first URI of this host's debian.sources).
set -euo pipefail
cd "$(dirname "$0")/.."

CONTAINERS_CONF=/etc/containers/containers.conf
# set_conf SECTION KEY VALUE: KEY = VALUE under [SECTION] of containers.conf, unless KEY is set there already.
set_conf() {
  if grep -qs "^[[:space:]]*$2[[:space:]]*=" "$CONTAINERS_CONF"; then
    return
  fi
  mkdir -p "$(dirname "$CONTAINERS_CONF")"
  if grep -qs "^\[$1\]" "$CONTAINERS_CONF"; then
    sed -i "/^\[$1\]/a $2 = $3" "$CONTAINERS_CONF"
  else
    printf '[%s]\n%s = %s\n' "$1" "$2" "$3" >>"$CONTAINERS_CONF"
  fi
  echo "podman_base: set [$1] $2 = $3 in $CONTAINERS_CONF"
}
set_conf containers default_ulimits '["nofile=20000:20000", "nproc=32768:32768"]'
# crun refuses this machine's hybrid cgroup v1 + v2 layout ("cgroups in hybrid mode not supported"); runc runs.
set_conf engine runtime '"runc"'

IMAGE=$(awk 'toupper($1) == "FROM" {print $2; exit}' Dockerfile)
if podman image exists "$IMAGE"; then
  echo "podman_base: $IMAGE exists ($(podman image inspect --format '{{.Id}}' "$IMAGE" | cut -c1-12)); not rebuilt"
  exit 0
fi
# python:<major.minor>-slim-<suite>: the Python version the suite's python3 must have, and the suite.
if [[ ! "$IMAGE" =~ ^python:([0-9]+\.[0-9]+)-slim-([a-z]+)$ ]]; then
  echo "podman_base: error: the Dockerfile's FROM $IMAGE is not python:X.Y-slim-SUITE" >&2
  exit 2
fi
PY_VERSION=${BASH_REMATCH[1]}
SUITE=${BASH_REMATCH[2]}
SOURCES=/etc/apt/sources.list.d/debian.sources
HOST_MIRROR=$(awk '$1 == "URIs:" {print $2; exit}' "$SOURCES" 2>/dev/null || true)
MIRROR=${PODMAN_BASE_MIRROR:-${HOST_MIRROR:-http://deb.debian.org/debian}}

started=$(date +%s)
rootfs=$(mktemp -d /var/tmp/podman-base.XXXXXX)
trap 'rm -rf "$rootfs"' EXIT
echo "podman_base: debootstrap $SUITE from $MIRROR into $rootfs"
debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
  "$SUITE" "$rootfs" "$MIRROR" >"$rootfs.log" 2>&1 || {
  tail -n 20 "$rootfs.log" >&2
  exit 1
}
rm -f "$rootfs.log"

# The host's view of the registries: its CA bundle (a registry reached through a TLS-inspecting proxy is trusted
# only with the host's own CA), its pip.conf, its Debian sources and apt settings.
cp /etc/ssl/certs/ca-certificates.crt "$rootfs/etc/ssl/certs/ca-certificates.crt"
if [ -d /usr/local/share/ca-certificates ]; then
  cp -r /usr/local/share/ca-certificates/. "$rootfs/usr/local/share/ca-certificates/"
fi
[ -f /etc/pip.conf ] && cp /etc/pip.conf "$rootfs/etc/pip.conf"
[ -f "$SOURCES" ] && cp "$SOURCES" "$rootfs/etc/apt/sources.list.d/" && rm -f "$rootfs/etc/apt/sources.list"
for conf in /etc/apt/apt.conf.d/*; do
  # Debian's own files (docker-clean, 70debconf, ...) are there already; the host's additions come along.
  [ -e "$rootfs/etc/apt/apt.conf.d/$(basename "$conf")" ] || cp "$conf" "$rootfs/etc/apt/apt.conf.d/"
done
# The host's PIP_* environment (a timeout, the CA bundle) as [global] settings of the image's pip.conf, since a
# build does not inherit the host's environment; a value naming a host path the image lacks (a local wheel folder)
# is left out.
python3 - "$rootfs" <<'EOF'
import configparser, os, sys
from pathlib import Path

root = Path(sys.argv[1])
conf = configparser.ConfigParser(interpolation=None)
conf.read(root / "etc/pip.conf")
if not conf.has_section("global"):
    conf.add_section("global")
for name, value in sorted(os.environ.items()):
    if not name.startswith("PIP_") or (value.startswith("/") and not (root / value.lstrip("/")).exists()):
        continue
    conf.set("global", name[len("PIP_"):].lower().replace("_", "-"), value)
with open(root / "etc/pip.conf", "w") as f:
    conf.write(f)
EOF

got=$(chroot "$rootfs" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [ "$got" != "$PY_VERSION" ]; then
  echo "podman_base: error: $SUITE's python3 is $got, the tag $IMAGE says $PY_VERSION" >&2
  exit 1
fi
rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*

tar -C "$rootfs" -c . | podman import --quiet \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'ENV LANG=C.UTF-8' \
  --change 'CMD ["python3"]' \
  --message "stand-in for $IMAGE: debootstrap --variant=minbase $SUITE + python3 $got (scripts/podman_base.sh)" \
  - "$IMAGE" >/dev/null
echo "podman_base: built $IMAGE (python $got on $SUITE) in $(($(date +%s) - started)) s," \
  "$(podman image inspect --format '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1 / 1e6}')"

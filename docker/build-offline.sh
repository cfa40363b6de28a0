#!/usr/bin/env bash
# Build heliform:latest with no image registry and no package index at build time:
#
#   1. a base image from Debian's packages: debootstrap (minbase) + python3 + python3-venv,
#      imported as heliform-base:$SUITE (docker import);
#   2. a wheelhouse: every wheel the image installs (the dependencies, the fast and plots
#      extras, the build backend), made with `pip wheel` on this host;
#   3. docker build --build-arg BASE=heliform-base:$SUITE, with the wheelhouse in the context.
#
# Steps 1 and 2 need Debian's mirror and PyPI once; their results are kept in $HELIFORM_CACHE
# (default /var/cache/heliform as root, else ~/.cache/heliform): base-$SUITE.tar and
# wheelhouse/. Copy that folder to an air-gapped machine and this script builds there from it
# alone. Run from anywhere, as root or as a member of the docker group (debootstrap needs root).
#
#   docker/build-offline.sh                 # build heliform:latest
#   SUITE=trixie docker/build-offline.sh    # another Debian suite (its python3 must match PYTHON's minor version)
#
# Environment: HELIFORM_CACHE, SUITE (bookworm), MIRROR (http://deb.debian.org/debian),
# PYTHON (python3: makes the wheelhouse; its X.Y must be the base's), TAG (heliform:latest).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
suite="${SUITE:-bookworm}"
mirror="${MIRROR:-http://deb.debian.org/debian}"
python="${PYTHON:-python3}"
tag="${TAG:-heliform:latest}"
base="heliform-base:${suite}"
if [ "$(id -u)" -eq 0 ]; then cache="${HELIFORM_CACHE:-/var/cache/heliform}"; else cache="${HELIFORM_CACHE:-$HOME/.cache/heliform}"; fi
mkdir -p "$cache"
t0=$(date +%s)
say() { echo "build-offline: $* ($(( $(date +%s) - t0 )) s)"; }

# 1. The base image: from the engine, else from the cached tarball, else from Debian's mirror.
if docker image inspect "$base" >/dev/null 2>&1; then
  say "base $base: already in the engine"
else
  tarball="$cache/base-${suite}.tar"
  if [ ! -s "$tarball" ]; then
    command -v debootstrap >/dev/null || { echo "build-offline: debootstrap is needed (apt-get install -y debootstrap)" >&2; exit 1; }
    rootfs="$(mktemp -d "$cache/rootfs.XXXXXX")"
    trap 'rm -rf "$rootfs"' EXIT
    say "debootstrap $suite from $mirror"
    debootstrap --variant=minbase --include=python3,python3-venv "$suite" "$rootfs" "$mirror" >"$cache/debootstrap.log" 2>&1 \
      || { tail -20 "$cache/debootstrap.log" >&2; exit 1; }
    chroot "$rootfs" apt-get clean
    rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin
    tar -C "$rootfs" -cf "$tarball.part" . && mv "$tarball.part" "$tarball"
    rm -rf "$rootfs"
    trap - EXIT
  fi
  say "docker import $tarball as $base"
  # An imported image has no environment: give it Debian's PATH and a UTF-8 locale.
  docker import --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' --change 'CMD ["python3"]' "$tarball" "$base" >/dev/null
fi
base_py="$(docker run --rm "$base" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
host_py="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$base_py" != "$host_py" ]; then
  echo "build-offline: $base has Python $base_py, $python is $host_py: binary wheels would not match." >&2
  echo "  Set PYTHON to a Python $base_py, or SUITE to a suite whose python3 is $host_py." >&2
  exit 1
fi

# 2. The wheelhouse, remade when pyproject.toml changes.
wheelhouse="$cache/wheelhouse"
stamp="$(sha256sum "$repo/pyproject.toml" | cut -c1-16)-py$host_py"
if [ "$(cat "$wheelhouse/.stamp" 2>/dev/null)" = "$stamp" ]; then
  say "wheelhouse $wheelhouse: up to date ($(ls "$wheelhouse"/*.whl | wc -l) wheels)"
else
  say "pip wheel into $wheelhouse"
  rm -rf "$wheelhouse" && mkdir -p "$wheelhouse"
  build_requires="$("$python" -c 'import sys, tomllib; print(*tomllib.load(open(sys.argv[1], "rb"))["build-system"]["requires"])' "$repo/pyproject.toml")"
  # shellcheck disable=SC2086  # the build requirements are words
  "$python" -m pip wheel --quiet --disable-pip-version-check -w "$wheelhouse" "$repo[fast,plots]" $build_requires
  rm -f "$wheelhouse"/heliform-*.whl   # the image builds the project from its sources
  echo "$stamp" >"$wheelhouse/.stamp"
fi

# 3. The image. The wheelhouse goes into the build context as docker/wheelhouse (git-ignored).
rm -rf "$repo/docker/wheelhouse"
cp -al "$wheelhouse" "$repo/docker/wheelhouse" 2>/dev/null || cp -a "$wheelhouse" "$repo/docker/wheelhouse"
trap 'rm -rf "$repo/docker/wheelhouse"' EXIT
say "docker build $tag on $base"
b0=$(date +%s)
docker build --build-arg "BASE=$base" -f "$repo/docker/Dockerfile" -t "$tag" "$repo"
size_mb=$(( $(docker image inspect -f '{{.Size}}' "$tag") / 1000000 ))
say "built $tag: $size_mb MB, docker build took $(( $(date +%s) - b0 )) s"

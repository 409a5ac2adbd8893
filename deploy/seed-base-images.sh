#!/usr/bin/env bash
# Seed the two base images the Dockerfile builds FROM, without any container registry.
#
# This workplace (and CI) reaches Debian's apt mirror, crates.io and PyPI but no image registry,
# so `FROM docker.io/library/debian:bookworm-slim` cannot be pulled. This script makes local
# stand-ins and tags them with the upstream names the Dockerfile defaults to, so `podman build .`
# runs with no build args here exactly as it does on a machine with a registry:
#
#   localhost/smagrip-base:bookworm        debootstrap --variant=minbase bookworm (+ updates and
#     = docker.io/library/debian:bookworm-slim   security fixes), apt caches and docs removed
#   localhost/smagrip-build-base:bookworm  the same + gcc, libc6-dev, pkg-config, ca-certificates
#     = docker.io/library/rust:1-bookworm  and this machine's Rust toolchain (`rustc --print
#                                          sysroot`) copied to /opt/rust: no toolchain can be
#                                          downloaded here and Debian's rustc is too old for
#                                          edition 2024. No pip, as in the real rust image: the
#                                          Dockerfile's ONNX Runtime stage installs it itself.
#
# Idempotent: an image that exists is kept (the build base is re-seeded when its Rust toolchain
# differs from this machine's). A lab with a registry needs none of this (docs/deploy.md).
#
# Usage: deploy/seed-base-images.sh [--force]
# Environment: SEED_MIRROR (default http://deb.debian.org/debian), SEED_SUITE (bookworm),
#   SEED_WORKDIR (default /var/tmp/smagrip-seed; removed afterwards), RUST_SYSROOT (default
#   `rustc --print sysroot`), BASE_IMAGE / BUILD_BASE_IMAGE (the tags).
# Needs root, debootstrap and podman (apt-get install debootstrap podman runc).
set -euo pipefail

suite="${SEED_SUITE:-bookworm}"
mirror="${SEED_MIRROR:-http://deb.debian.org/debian}"
base_image="${BASE_IMAGE:-localhost/smagrip-base:$suite}"
build_image="${BUILD_BASE_IMAGE:-localhost/smagrip-build-base:$suite}"
work="${SEED_WORKDIR:-/var/tmp/smagrip-seed}"
force=0
[ "${1:-}" = "--force" ] && force=1

log() { printf '[seed] %s\n' "$*" >&2; }

if [ "$(id -u)" != 0 ]; then
  echo "seed-base-images.sh: needs root (debootstrap, chroot)" >&2
  exit 1
fi
for tool in debootstrap podman; do
  command -v "$tool" >/dev/null || { echo "seed-base-images.sh: $tool is not installed" >&2; exit 1; }
done

sysroot="${RUST_SYSROOT:-$(rustc --print sysroot)}"
rust_version="$("$sysroot/bin/rustc" --version | awk '{print $2}')"

need_base=$force
need_build=$force
podman image exists "$base_image" || need_base=1
if podman image exists "$build_image"; then
  have="$(podman image inspect --format '{{ index .Config.Labels "org.smagrip.rustc" }}' "$build_image")"
  if [ "$have" != "$rust_version" ]; then
    log "$build_image has rustc '$have', this machine $rust_version: re-seeding it"
    need_build=1
  fi
else
  need_build=1
fi
# The names the Dockerfile builds FROM by default (UPSTREAM_BASE / UPSTREAM_BUILD_BASE).
upstream_base="${UPSTREAM_BASE:-docker.io/library/debian:$suite-slim}"
upstream_build="${UPSTREAM_BUILD_BASE:-docker.io/library/rust:1-$suite}"
tag_upstream() {
  podman tag "$base_image" "$upstream_base"
  podman tag "$build_image" "$upstream_build"
  log "tagged $base_image as $upstream_base, $build_image as $upstream_build"
}

if [ "$need_base" = 0 ] && [ "$need_build" = 0 ]; then
  log "$base_image and $build_image exist (rustc $rust_version); nothing to do (--force re-seeds)"
  tag_upstream
  exit 0
fi

rootfs="$work/rootfs"
mounted=()
cleanup() {
  for m in "${mounted[@]}"; do umount -l "$m" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
rm -rf "$work"
mkdir -p "$work"

# chroot_run DIR CMD...: run in the rootfs with /proc, /dev/pts and the host's DNS.
chroot_run() {
  local dir="$1"
  shift
  cp /etc/resolv.conf "$dir/etc/resolv.conf"
  if ! mountpoint -q "$dir/proc"; then
    mount -t proc proc "$dir/proc"
    mounted+=("$dir/proc")
  fi
  if ! mountpoint -q "$dir/dev/pts"; then
    mount -t devpts -o newinstance,ptmxmode=0666 devpts "$dir/dev/pts"
    mounted+=("$dir/dev/pts")
  fi
  DEBIAN_FRONTEND=noninteractive LC_ALL=C chroot "$dir" "$@"
}

# unmount DIR: undo chroot_run's mounts (before copying or packing the rootfs).
unmount() {
  umount -l "$1/dev/pts" 2>/dev/null || true
  umount -l "$1/proc" 2>/dev/null || true
}

# slim DIR: drop what a container never needs (as debian:*-slim does), then unmount.
slim() {
  local dir="$1"
  chroot_run "$dir" apt-get clean
  rm -rf "$dir"/var/lib/apt/lists/* "$dir"/var/cache/apt/*.bin "$dir"/var/log/*.log \
    "$dir"/var/log/apt/* "$dir"/tmp/* "$dir"/usr/share/doc/* "$dir"/usr/share/man/* \
    "$dir"/usr/share/info/* "$dir"/usr/share/locale/* "$dir"/usr/share/lintian/*
  : >"$dir/etc/resolv.conf"
  unmount "$dir"
}

# import DIR TAG CHANGES...: tar the rootfs into an image (numeric owners, no timestamps drift).
import() {
  local dir="$1" tag="$2"
  shift 2
  local args=()
  for c in "$@"; do args+=(--change "$c"); done
  tar --numeric-owner --xattrs -C "$dir" -c . | podman import --quiet "${args[@]}" - "$tag" >/dev/null
  log "imported $tag ($(podman image inspect --format '{{.Size}}' "$tag" | numfmt --to=iec))"
}

t0=$SECONDS
log "debootstrap --variant=minbase $suite from $mirror"
debootstrap --variant=minbase "$suite" "$rootfs" "$mirror" >"$work/debootstrap.log" 2>&1 || {
  tail -30 "$work/debootstrap.log" >&2
  exit 1
}
# Updates and security fixes, which debootstrap (one suite only) does not take.
security_mirror="${SEED_SECURITY_MIRROR:-${mirror%/debian}/debian-security}"
cat >"$rootfs/etc/apt/sources.list" <<EOF
deb $mirror $suite main
deb $mirror $suite-updates main
deb $security_mirror $suite-security main
EOF
# Containers: no recommends, no docs (as the official slim images do).
cat >"$rootfs/etc/apt/apt.conf.d/90smagrip-container" <<'EOF'
APT::Install-Recommends "false";
APT::Install-Suggests "false";
EOF
cat >"$rootfs/etc/dpkg/dpkg.cfg.d/90smagrip-nodoc" <<'EOF'
path-exclude=/usr/share/doc/*
path-exclude=/usr/share/man/*
path-exclude=/usr/share/info/*
path-exclude=/usr/share/locale/*
EOF
chroot_run "$rootfs" apt-get update -qq
chroot_run "$rootfs" apt-get -y -qq dist-upgrade >"$work/apt-upgrade.log" 2>&1 ||
  { tail -30 "$work/apt-upgrade.log" >&2; exit 1; }
unmount "$rootfs"
log "rootfs ready ($((SECONDS - t0)) s)"

path=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
common=(
  "ENV LANG=C.UTF-8"
  "CMD [\"bash\"]"
  "LABEL org.opencontainers.image.description=\"Debian $suite minbase, seeded by smagrip deploy/seed-base-images.sh\""
)

if [ "$need_build" = 1 ]; then
  build="$work/build-rootfs"
  cp -a "$rootfs" "$build"
  log "build base: gcc libc6-dev pkg-config ca-certificates"
  chroot_run "$build" apt-get install -y -qq gcc libc6-dev pkg-config ca-certificates \
  >"$work/apt-build.log" 2>&1 || { tail -30 "$work/apt-build.log" >&2; exit 1; }
  slim "$build"
  # Only what compiling needs: bin/, lib/ (rustc's libLLVM and the std rlibs), libexec/; not
  # share/ (800 MB of HTML docs).
  log "Rust $rust_version from $sysroot -> /opt/rust"
  mkdir -p "$build/opt/rust"
  cp -a "$sysroot/bin" "$sysroot/lib" "$sysroot/libexec" "$build/opt/rust/" 2>/dev/null ||
    cp -a "$sysroot/bin" "$sysroot/lib" "$build/opt/rust/"
  "$build/opt/rust/bin/rustc" --version >/dev/null
  import "$build" "$build_image" "${common[@]}" \
    "ENV PATH=/opt/rust/bin:/usr/local/cargo/bin:$path" \
    "ENV CARGO_HOME=/usr/local/cargo" \
    "LABEL org.smagrip.rustc=$rust_version"
  rm -rf "$build"
fi

if [ "$need_base" = 1 ]; then
  slim "$rootfs"
  import "$rootfs" "$base_image" "${common[@]}" "ENV PATH=$path"
fi
tag_upstream
log "done in $((SECONDS - t0)) s"

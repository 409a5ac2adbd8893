#!/bin/bash
# Container entrypoint: `smagrip "$@"` (default `serve`), after two conveniences.
#
# - The API token from a file (Docker/Podman/compose secret, Kubernetes Secret volume):
#   SMAGRIP_TOKEN_FILE (default /run/secrets/smagrip_token) is read when SMAGRIP_TOKEN is not
#   set. Nothing else is made up: without a token the daemon refuses to listen on 0.0.0.0, as
#   it does outside a container.
# - `podman run IMAGE --speed 20` means `smagrip serve --speed 20`.
set -euo pipefail

if [ -z "${SMAGRIP_TOKEN:-}" ] && [ -n "${SMAGRIP_TOKEN_FILE:-}" ] && [ -e "$SMAGRIP_TOKEN_FILE" ]; then
  if [ ! -r "$SMAGRIP_TOKEN_FILE" ]; then
    echo "smagrip-entrypoint: $SMAGRIP_TOKEN_FILE is not readable by uid $(id -u)" >&2
    exit 1
  fi
  # $(<file) drops the trailing newline(s) an editor or `echo` leaves.
  SMAGRIP_TOKEN="$(<"$SMAGRIP_TOKEN_FILE")"
  export SMAGRIP_TOKEN
fi

if [ "$#" -eq 0 ] || [ "${1#-}" != "$1" ]; then
  set -- serve "$@"
fi

if [ "$1" = serve ] && [ -z "${SMAGRIP_TOKEN:-}" ]; then
  echo "smagrip-entrypoint: no API token: pass -e SMAGRIP_TOKEN=... or mount a secret at" \
    "${SMAGRIP_TOKEN_FILE:-/run/secrets/smagrip_token} (see docs/deploy.md); the daemon refuses" \
    "non-loopback listening without one" >&2
fi

exec /usr/local/bin/smagrip "$@"

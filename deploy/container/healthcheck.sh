#!/bin/bash
# The image's HEALTHCHECK: GET /healthz over bash's /dev/tcp, because the runtime image has no
# curl or wget (bash is in every Debian base, minbase and -slim alike; curl would add ~10 MB of
# libraries and a TLS stack to a daemon that never makes an outbound request).
#
# Liveness only: /healthz answers while the process serves requests. Not /readyz, which fails
# while a fault is latched: restarting the container would not fix that and must not hide it
# (alert on smagrip_fault_latched instead, deploy/prometheus/alerts.yml).
#
# Address: SMAGRIP_HEALTHCHECK_ADDR, else SMAGRIP_LISTEN (0.0.0.0 and [::] mean this host).
set -euo pipefail
addr="${SMAGRIP_HEALTHCHECK_ADDR:-${SMAGRIP_LISTEN:-127.0.0.1:8080}}"
port="${addr##*:}"
host="${addr%:*}"
host="${host#[}"
host="${host%]}"
case "$host" in
  0.0.0.0 | "") host=127.0.0.1 ;;
  ::) host=::1 ;;
esac
exec 3<>"/dev/tcp/$host/$port"
printf 'GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n' >&3
IFS=$' \r' read -r -t 5 version code _ <&3 || true
if [ "${code:-}" = 200 ]; then
  exit 0
fi
echo "smagrip-healthcheck: GET http://$addr/healthz answered '${version:-} ${code:-nothing}'" >&2
exit 1

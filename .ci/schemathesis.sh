#!/usr/bin/env bash
# schemathesis (PyPI) over the daemon's own OpenAPI document (issue #13, docs/api.md): every
# operation, positive and negative inputs, with the checks not_a_server_error,
# status_code_conformance, content_type_conformance and response_schema_conformance. Any
# failure fails CI: an undocumented status, a 5xx, a body that is not its schema.
#
# Runs the release binary that `cargo test --release` built, on the simulated plant at 20x,
# in a throw-away data dir. Called by .ci/run; alone: bash .ci/schemathesis.sh
set -euo pipefail
cd "$(dirname "$0")/.."

python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
  schemathesis==4.32.5
bin=target/release/smagrip
[ -x "$bin" ] || cargo build --release --locked --bin smagrip
data="$(mktemp -d /tmp/smagrip-schemathesis.XXXXXX)"
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
SMAGRIP_LOG=warn "$bin" serve --listen "127.0.0.1:$port" --data-dir "$data" --speed 20 &
pid=$!
cleanup() {
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
  rm -rf "$data"
}
trap cleanup EXIT
for _ in $(seq 100); do
  curl -fsS -o /dev/null "http://127.0.0.1:$port/healthz" 2>/dev/null && break
  sleep 0.1
done
# Deterministic and bounded: a fixed seed, 100 examples per operation (about half a minute).
st --config-file .ci/schemathesis.toml --no-color run "http://127.0.0.1:$port/api/v1/openapi.json" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance \
  --max-examples 100 --seed 13 --generation-database none --workers 1 --request-timeout 15

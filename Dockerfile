# smagrip: the daemon in a container (docs/deploy.md).
#
#   docker build -t smagrip .             # anywhere with a registry: upstream Debian and Rust bases
#   podman build --format docker --runtime runc --ulimit nofile=1024:1024 --ulimit nproc=1024:1024 -t smagrip .
#   podman run --runtime runc --ulimit nofile=1024:1024 --ulimit nproc=1024:1024 \
#     -p 127.0.0.1:8080:8080 -e SMAGRIP_TOKEN="$(openssl rand -hex 16)" -v smagrip-data:/var/lib/smagrip smagrip
#
# Sim mode by default (the calibrated plant in real time, the shipped DQN on ONNX Runtime).
# `--format docker`: the OCI image format has no HEALTHCHECK, and buildah drops it.
# BASE is the runtime's Debian, BUILD_BASE needs cargo/rustc >= 1.91, a C compiler and apt (the
# ONNX Runtime stage installs python3-pip when it is missing, as in rust:1-bookworm). Without a
# registry (this project's CI), deploy/seed-base-images.sh builds local stand-ins under these
# two names, so the same `podman build .` with no build args works there too.

ARG BASE=docker.io/library/debian:bookworm-slim
ARG BUILD_BASE=docker.io/library/rust:1-bookworm

# --- ONNX Runtime's shared library, from PyPI's wheel (deploy/fetch-onnxruntime.sh) ----------
FROM ${BUILD_BASE} AS onnxruntime
ARG ONNXRUNTIME_VERSION=1.24.4
COPY deploy/fetch-onnxruntime.sh /usr/local/bin/fetch-onnxruntime
# pip downloads the wheel (PyPI, or the index PIP_INDEX_URL names); the rust image has none.
# hadolint ignore=DL3008
RUN if ! python3 -m pip --version >/dev/null 2>&1; then \
      apt-get update -qq \
      && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends python3-pip >/dev/null \
      && rm -rf /var/lib/apt/lists/*; \
    fi \
    && ONNXRUNTIME_VERSION="${ONNXRUNTIME_VERSION}" fetch-onnxruntime /opt/onnxruntime/lib

# --- the release binary ----------------------------------------------------------------------
FROM ${BUILD_BASE} AS build
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV CARGO_HOME=/usr/local/cargo \
    CARGO_TERM_COLOR=never \
    CARGO_INCREMENTAL=0 \
    CARGO_PROFILE_RELEASE_DEBUG=false
WORKDIR /src
# Dependencies first, against stub sources: this layer is rebuilt only when Cargo.toml,
# Cargo.lock, build.rs or the .proto change, not on every source edit. The stubs are the
# targets the manifest names: src/lib.rs, src/main.rs and every [[bench]], [[test]],
# [[example]] and [[bin]] section at its default path (cargo refuses a manifest whose
# targets are missing).
COPY Cargo.toml Cargo.lock build.rs ./
COPY proto/ proto/
# The link's framing and messages (a path dependency, shared with the firmware).
COPY firmware/core/ firmware/core/
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    mkdir -p src \
    && echo 'fn main() {}' > src/main.rs \
    && touch src/lib.rs \
    && awk '/^\[\[(bench|test|example|bin)\]\]/ { kind = $0; gsub(/[][]/, "", kind); next } \
            kind != "" && /^name *=/ { n = $0; gsub(/^name *= *"|"$/, "", n); \
              dir = kind == "bench" ? "benches" : kind == "test" ? "tests" : kind == "example" ? "examples" : "src/bin"; \
              print dir "/" n ".rs"; kind = "" }' Cargo.toml \
       | while read -r stub; do mkdir -p "$(dirname "$stub")" && echo 'fn main() {}' > "$stub"; done \
    && cargo build --release --locked --bin smagrip \
    && rm -rf src benches tests examples \
       target/release/smagrip* target/release/deps/smagrip-* target/release/deps/libsmagrip-*
COPY src/ src/
COPY benches/ benches/
COPY models/ models/
# Only the committed bundle: src/server/web.rs embeds web/dist/ (no node or npm here).
COPY web/dist/ web/dist/
# The git revision for smagrip_build_info (there is no .git in the context).
ARG REVISION=unknown
# COPY keeps the context's mtimes, older than the stub build: touch so cargo rebuilds the crate.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    touch src/main.rs src/lib.rs \
    && SMAGRIP_GIT_REVISION="${REVISION}" cargo build --release --locked --bin smagrip \
    && install -D -m 0755 target/release/smagrip /out/usr/local/bin/smagrip \
    && /out/usr/local/bin/smagrip --version

# --- runtime ---------------------------------------------------------------------------------
FROM ${BASE} AS runtime
ARG ONNXRUNTIME_VERSION=1.24.4
ARG VERSION=0.1.0
ARG REVISION=unknown
ARG CREATED=unknown
LABEL org.opencontainers.image.title="smagrip" \
      org.opencontainers.image.description="Temperature control daemon for a two-way SMA-spring tendon-driven gripper (DQN, PID, bang-bang); simulated plant by default" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.created="${CREATED}" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0" \
      org.opencontainers.image.documentation="docs/deploy.md" \
      org.smagrip.onnxruntime="${ONNXRUNTIME_VERSION}"

# A fixed non-root uid (Kubernetes runAsNonRoot needs a numeric USER), in dialout for the
# serial device; its home is the data volume.
RUN groupadd --system --gid 10001 smagrip \
    && useradd --system --uid 10001 --gid smagrip --groups dialout \
       --home-dir /var/lib/smagrip --no-create-home --shell /usr/sbin/nologin smagrip \
    && install -d -o smagrip -g smagrip -m 0750 /var/lib/smagrip

COPY --from=onnxruntime /opt/onnxruntime/ /opt/onnxruntime/
COPY --from=build /out/ /
COPY --chmod=0644 models/*.onnx models/*.card.json models/plant-nominal.toml /usr/share/smagrip/models/
COPY --chmod=0755 deploy/container/entrypoint.sh /usr/local/bin/smagrip-entrypoint
COPY --chmod=0755 deploy/container/healthcheck.sh /usr/local/bin/smagrip-healthcheck

# Sim mode on every interface: the daemon then requires a token (SMAGRIP_TOKEN, or the secret
# file SMAGRIP_TOKEN_FILE that the entrypoint reads) and refuses to start without one.
# DL3064 flags SMAGRIP_TOKEN_FILE for its name: it is the path of the secret, not the secret.
# hadolint ignore=DL3064
ENV SMAGRIP_LISTEN=0.0.0.0:8080 \
    SMAGRIP_DATA_DIR=/var/lib/smagrip \
    SMAGRIP_TOKEN_FILE=/run/secrets/smagrip_token \
    SMAGRIP_ONNXRUNTIME_LIB=/opt/onnxruntime/lib/libonnxruntime.so.${ONNXRUNTIME_VERSION}

VOLUME ["/var/lib/smagrip"]
WORKDIR /var/lib/smagrip
# The REST/WebSocket API, the dashboard and GET /metrics (Prometheus) share this port.
EXPOSE 8080/tcp
# uid only, not uid:gid: with a group given, runtimes drop the supplementary groups (dialout).
USER 10001
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 CMD ["/usr/local/bin/smagrip-healthcheck"]
ENTRYPOINT ["/usr/local/bin/smagrip-entrypoint"]
CMD ["serve"]

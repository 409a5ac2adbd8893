# smagrip + Prometheus + Grafana, sim mode (docs/deploy.md).
#
#   mkdir -p secrets && openssl rand -hex 32 > secrets/smagrip_token   # the API token
#   docker compose -f deploy/docker-compose.yml up -d --build          # or: podman-compose ...
#
# Then: the dashboard and API at http://localhost:8080 (mutations need the token),
# Prometheus at http://localhost:9090 (Alerts tab), Grafana at http://localhost:3000 (admin /
# admin on first login, then the "smagrip" dashboard). Every port is published on 127.0.0.1
# only; put a reverse proxy with TLS in front to reach them from the lab network.
#
# Build variables (environment of `docker compose`, all optional):
#   SMAGRIP_BASE        runtime base image  (default docker.io/library/debian:bookworm-slim)
#   SMAGRIP_BUILD_BASE  build base image    (default docker.io/library/rust:1-bookworm;
#                       needs cargo/rustc >= 1.91, a C compiler and apt or pip)
#   SMAGRIP_REVISION    git revision shown by smagrip_build_info (default unknown), e.g.
#                       SMAGRIP_REVISION=$(git rev-parse HEAD) docker compose ... up --build
# Without a registry, deploy/seed-base-images.sh makes local stand-ins under the default names.
# Prometheus and Grafana are pulled from a registry: this file is validated (YAML, the files it
# mounts), not run, in CI, which has none.
name: smagrip

services:
  smagrip:
    build:
      context: ..
      dockerfile: Dockerfile
      args:
        BASE: ${SMAGRIP_BASE:-docker.io/library/debian:bookworm-slim}
        BUILD_BASE: ${SMAGRIP_BUILD_BASE:-docker.io/library/rust:1-bookworm}
        REVISION: ${SMAGRIP_REVISION:-unknown}
    image: localhost/smagrip:latest
    restart: unless-stopped
    environment:
      # SMAGRIP_SPEED: "20"        # accelerated plant for demos
      SMAGRIP_LOG_FORMAT: json
    secrets:
      - smagrip_token              # -> /run/secrets/smagrip_token, read by the entrypoint
    volumes:
      - smagrip-data:/var/lib/smagrip
    ports:
      - "127.0.0.1:8080:8080"
    ulimits:
      # Explicit, because podman's default nofile (1048576) can exceed a host's hard limit.
      nofile: {soft: 1024, hard: 1024}
      nproc: {soft: 1024, hard: 1024}
      # RLIMIT_RTPRIO lets the non-root daemon put its control thread under SCHED_FIFO
      # (realtime_priority = 10, docs/deploy.md) without CAP_SYS_NICE. Only a runtime allowed
      # to raise limits (rootful, with CAP_SYS_RESOURCE) can set it; elsewhere the container
      # would not start, so it is opt-in. Pointless for the simulated plant anyway.
      # rtprio: {soft: 10, hard: 10}
    # For the real MCU on the host (deploy/systemd/99-smagrip.rules makes the link):
    # devices:
    #   - /dev/smagrip-0:/dev/ttyMCU
    # group_add:
    #   - "20"                     # the host's dialout gid, owner of the device
    # environment: SMAGRIP_SERIAL_PORT: /dev/ttyMCU (grasp verdicts then come from an observer)
    healthcheck:
      test: ["CMD", "/usr/local/bin/smagrip-healthcheck"]
      interval: 15s
      timeout: 5s
      start_period: 20s
      retries: 3

  prometheus:
    image: docker.io/prom/prometheus:v2.53.4
    restart: unless-stopped
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=30d
      - --web.enable-lifecycle
    volumes:
      - ./prometheus:/etc/prometheus:ro
      - prometheus-data:/prometheus
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      - smagrip

  grafana:
    image: docker.io/grafana/grafana-oss:11.6.0
    restart: unless-stopped
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"      # read-only viewers on the lab network
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/smagrip.json
      GF_ANALYTICS_REPORTING_ENABLED: "false"
      GF_ANALYTICS_CHECK_FOR_UPDATES: "false"
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      - prometheus

secrets:
  smagrip_token:
    file: ./secrets/smagrip_token

volumes:
  smagrip-data:
  prometheus-data:
  grafana-data:

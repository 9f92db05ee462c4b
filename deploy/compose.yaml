# A learner and simulator workers on one host with Docker Compose (not run in this project's CI
# machine: no container runtime there; see deploy/README.md).
#
#   deploy/make-secrets.sh --world-readable     # TLS certificate + tokens in deploy/secrets/
#   docker compose -f deploy/compose.yaml up --build --scale sim=3
#   docker compose -f deploy/compose.yaml run --rm cli curve --experiment=pendulum
#
# The learner listens on every interface inside its container with TLS and bearer tokens (with
# neither, reps-server starts anyway but rebinds to 127.0.0.1, logging "listening on loopback
# only", and the sim containers cannot reach it); the host sees gRPC on 127.0.0.1:50051 and the
# metrics page on 127.0.0.1:9090. Its store lives in the named volume learner-data, so
# `docker compose down` (without -v) and `up` resume the experiment.
name: np-reps

x-image: &image
  image: np-reps:latest

services:
  learner:
    <<: *image
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
      - reps-server
      - --listen=0.0.0.0:50051
      - --data_dir=/data
      - --experiments=/etc/reps/experiments/pendulum.textproto
      - --tls_cert=/secrets/server.pem
      - --tls_key=/secrets/server.key
      - --tokens_file=/secrets/tokens
      - --metrics_port=9090
      - --metrics_host=0.0.0.0
      - --shutdown_grace=30s
    volumes:
      - learner-data:/data
      - ./secrets:/secrets:ro
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9090:9090"
    stop_signal: SIGTERM
    stop_grace_period: 45s   # > --shutdown_grace, so a running update can finish and be stored
    restart: unless-stopped

  sim:
    <<: *image
    command:
      - reps-sim
      - --server=learner:50051
      - --tls_ca=/secrets/server.pem
      - --token_file=/secrets/worker.token
      - --experiment=pendulum
      - --workers=4
      - --rate_hz=10          # real time, the robot's control rate; 0: as fast as possible
      - --connect_timeout=120s
    volumes:
      - ./secrets:/secrets:ro
    depends_on:
      - learner
    stop_signal: SIGTERM
    stop_grace_period: 30s   # reps-sim uploads what it holds (--drain_timeout, 15 s)
    restart: unless-stopped

  # An operator's shell: `docker compose run --rm cli <command>` (admin token).
  cli:
    <<: *image
    entrypoint:
      - reps-cli
      - --server=learner:50051
      - --tls_ca=/secrets/server.pem
      - --token_file=/secrets/admin.token
    command: ["status"]
    volumes:
      - ./secrets:/secrets:ro
    profiles: ["tools"]

volumes:
  learner-data: {}

# The lanechange stack: the bridge the simulator connects to, a headless mock simulator that
# drives laps against it, (profile "train") a trainer that writes checkpoints and (profile
# "cluster") a Ray head plus scalable Ray workers for evaluate --ray, train --actors and sweep.
#
#   docker compose up bridge            # serve the real simulator on 127.0.0.1:4567
#   docker compose up mock-sim          # bridge + one mock lap; summary in volume "results"
#   docker compose --profile train up train
#   export RAY_AUTH_TOKEN=$(openssl rand -hex 32)
#   docker compose --profile cluster up -d --scale ray-worker=3
#   docker compose exec ray-head lanechange evaluate --ray auto --episodes 100 --json /results/table2.json
#
# Never run these services with `network_mode: host` (or `docker run --network host`): the
# bridge binds 0.0.0.0 inside its container, which with host networking on Linux means every
# interface of the host. Publish ports on 127.0.0.1 as below instead.
x-logging: &logging
  # The bridge logs a line per decision: rotate, so a long session cannot fill the disk.
  driver: json-file
  options:
    max-size: "10m"
    max-file: "5"

x-hardening: &hardening
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  pids_limit: 256
  tmpfs: ["/tmp"]
  logging: *logging

x-ray: &ray
  image: lanechange:latest
  <<: *hardening
  profiles: ["cluster"]
  pids_limit: 4096  # Ray runs a process per worker and many threads each
  shm_size: "1gb"  # Ray's object store lives in /dev/shm
  environment:
    # Token authentication between the Ray processes; the token is yours to set (README).
    RAY_AUTH_MODE: token
    RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:-}
    RAY_USAGE_STATS_ENABLED: "0"
  volumes:
    - results:/results
    - runs:/runs
  mem_limit: 4g

services:
  bridge:
    build: .
    image: lanechange:latest
    <<: *hardening
    command: ["lanechange", "serve", "--host", "0.0.0.0", "--port", "4567"]
    ports:
      # Host loopback only: never publish the bridge on all host interfaces.
      - "127.0.0.1:4567:4567"
    mem_limit: 1g
    healthcheck:
      # Probes the port `serve` recorded in $LANECHANGE_HEALTH_FILE, whatever --port says.
      test: ["CMD", "python", "-m", "lanechange.healthcheck"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    restart: unless-stopped

  mock-sim:
    image: lanechange:latest
    <<: *hardening
    command: ["lanechange", "sim", "--url", "ws://bridge:4567", "--laps", "1", "--ticks-per-cycle", "3", "--json", "/results/summary.json"]
    depends_on:
      bridge:
        condition: service_healthy
    volumes:
      - results:/results
    mem_limit: 1g
    healthcheck:
      disable: true  # no bridge in this container; the image's check would probe nothing

  train:
    image: lanechange:latest
    <<: *hardening
    profiles: ["train"]
    command: ["lanechange", "train", "--episodes", "100", "--out", "/runs/train"]
    volumes:
      - runs:/runs
    mem_limit: 4g
    healthcheck:
      disable: true  # a long run is busy, not unhealthy; progress is in the logs and /runs

  ray-head:
    <<: *ray
    command:
      - sh
      - -c
      - >-
        test -n "$$RAY_AUTH_TOKEN" || { echo "ray-head: set RAY_AUTH_TOKEN (e.g. export
        RAY_AUTH_TOKEN=$$(openssl rand -hex 32)) before docker compose up" >&2; exit 2; };
        exec ray start --head --block --port 6379 --num-cpus ${RAY_HEAD_CPUS:-2}
        --dashboard-host 0.0.0.0 --dashboard-port 8265 --ray-client-server-port 10001
        --disable-usage-stats
    ports:
      # Dashboard (and job submission) and the Ray client, on the host's loopback only.
      - "127.0.0.1:8265:8265"
      - "127.0.0.1:10001:10001"
    healthcheck:
      test: ["CMD", "ray", "health-check", "--address", "127.0.0.1:6379"]
      interval: 15s
      timeout: 10s
      start_period: 30s
      retries: 3

  ray-worker:
    <<: *ray
    # Scalable: docker compose --profile cluster up --scale ray-worker=N
    command:
      - sh
      - -c
      - >-
        test -n "$$RAY_AUTH_TOKEN" || { echo "ray-worker: set RAY_AUTH_TOKEN" >&2; exit 2; };
        exec ray start --address ray-head:6379 --block --num-cpus ${RAY_WORKER_CPUS:-2}
        --disable-usage-stats
    depends_on:
      ray-head:
        condition: service_healthy
    healthcheck:
      disable: true  # the head's check covers the cluster; a lost worker is replaced by Ray

volumes:
  results:
  runs:

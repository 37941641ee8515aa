# The lanechange stack: the bridge the simulator connects to, a headless mock simulator that
# drives laps against it, and (profile "train") a trainer that writes checkpoints.
#
#   docker compose up bridge            # serve the real simulator on 127.0.0.1:4567
#   docker compose up mock-sim          # bridge + one mock lap; summary in volume "results"
#   docker compose --profile train up train
x-hardening: &hardening
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  pids_limit: 256
  tmpfs: ["/tmp"]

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
      test: ["CMD", "python", "-c", "import json, sys, urllib.request; sys.exit(0 if json.load(urllib.request.urlopen('http://127.0.0.1:4567/healthz', timeout=2))['status'] == 'ok' else 1)"]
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

  train:
    image: lanechange:latest
    <<: *hardening
    profiles: ["train"]
    command: ["lanechange", "train", "--episodes", "100", "--out", "/runs/train"]
    volumes:
      - runs:/runs
    mem_limit: 4g

volumes:
  results:
  runs:

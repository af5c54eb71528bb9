# A Zenoh router, three farsight servers connected to it as Zenoh clients (one fleet:
# each vehicle is served by one of them, docs/API.md "Scaling out: a fleet"), an HTTP
# load balancer in front of them, and a replay job that sends frames through the router.
# Scouting is off everywhere: every node names its endpoints. The router admits only the user of its
# dictionary (`zenoh_users`); the servers and the replay log in with the zenoh client
# config `zenoh_client`. Not run on the development machines (no Docker engine there);
# the setup lines below are run, and the router's config started with them, by
# tests/tests/e2e_zenoh.rs.
#
#   echo "$(openssl rand -hex 32)" > docker/api-tokens.txt
#   zenoh_password="$(openssl rand -hex 32)"
#   echo "farsight:$zenoh_password" > docker/zenoh-users.txt
#   echo "{ transport: { auth: { usrpwd: { user: \"farsight\", password: \"$zenoh_password\" } } } }" > docker/zenoh-client.json5
#   docker compose -f docker/compose.yaml up --build
name: farsight

# The three server replicas share everything but their name and published port.
x-farsight-server: &farsight-server
  build: { context: .., dockerfile: docker/Dockerfile, target: server }
  depends_on: [zenohd]
  # HTTP binds all interfaces inside the container, so a token is required. Zenoh logs
  # in to the router with the credentials of `zenoh_client` and, started before the
  # router answers, keeps trying (zenoh's client mode gives up at once by default):
  # `connect/timeout_ms=-1` waits for the router without end, retrying after 1 s, then
  # 2 s, then every 4 s (`connect/retry`), and `connect/exit_on_failure=false` never
  # ends the process for it. Meanwhile /readyz does not answer, so the health check
  # holds the load balancer and the replay back.
  # farsight-server command (parsed and resolved by the cli::serve tests and by
  # tests/tests/example_configs.rs):
  command: ["serve", "--http-addr", "0.0.0.0:8080", "--api-token-file", "/run/secrets/api_tokens", "--workers", "2", "--zenoh-mode", "client", "--zenoh-connect", "tcp/zenohd:7447", "--zenoh-config", "/run/secrets/zenoh_client", "--zenoh-set", "connect/timeout_ms=-1", "--zenoh-set", "connect/exit_on_failure=false", "--zenoh-set", "connect/retry={period_init_ms:1000,period_max_ms:4000,period_increase_factor:2}"]
  secrets: [api_tokens, zenoh_client]
  restart: unless-stopped
  # Two workers, each allowed frame_memory_mib (2048 MiB) of working memory at once,
  # plus the model memory's ceiling (memory_total_bytes, 512 MiB) and the rest of the
  # process.
  deploy:
    resources:
      limits: { cpus: "2", memory: 5g }
  healthcheck:
    # No curl in the slim image: bash's /dev/tcp probes the server's own HTTP port
    # (bash, not CMD-SHELL's /bin/sh, which is dash there and has no /dev/tcp; the
    # probe is run against a real server by tests/tests/e2e_http.rs).
    test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /readyz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q '200 OK' <&3"]
    interval: 10s
    start_period: 30s

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
    # The accepted users (`transport/auth/usrpwd/dictionary_file` of router.json5).
    secrets: [zenoh_users]
    # Vehicles and planners on the host join here; nobody gets in without a user and
    # password of the dictionary. Published on the host's loopback: publish it on an
    # address the vehicles reach (and add TLS, zenoh/tls.json5) to serve a real fleet.
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped
    deploy:
      resources:
        limits: { cpus: "1", memory: 512m }

  # One fleet: the replicas find each other through the router's liveliness tokens and
  # share the vehicles; HTTP is stateless per frame, so the load balancer may send any
  # request to any of them. Each replica's own port (host loopback 8081-8083) shows its
  # live page and its /metrics, which the balancer's round robin cannot.
  server-1:
    <<: *farsight-server
    ports: ["127.0.0.1:8081:8080"]
  server-2:
    <<: *farsight-server
    ports: ["127.0.0.1:8082:8080"]
  server-3:
    <<: *farsight-server
    ports: ["127.0.0.1:8083:8080"]

  # Round-robin HTTP over the replicas (nginx.conf), published on the host's loopback.
  http-lb:
    image: nginx:1.27-alpine
    depends_on:
      server-1: { condition: service_healthy }
      server-2: { condition: service_healthy }
      server-3: { condition: service_healthy }
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "127.0.0.1:8080:8080"
    restart: unless-stopped
    deploy:
      resources:
        limits: { cpus: "0.5", memory: 128m }

  replay:
    build: { context: .., dockerfile: docker/Dockerfile, target: replay }
    depends_on:
      server-1: { condition: service_healthy }
      server-2: { condition: service_healthy }
      server-3: { condition: service_healthy }
    # Frames of the synthetic data set by Zenoh request/reply through the router, logged
    # in with the servers' credentials. A one-off job: not restarted.
    command: ["synth:ds1", "--frames", "20", "--zenoh", "tcp/zenohd:7447", "--zenoh-config", "/run/secrets/zenoh_client", "--mode", "query", "--rate", "10", "--no-progress"]
    secrets: [zenoh_client]
    restart: "no"
    deploy:
      resources:
        limits: { cpus: "1", memory: 1g }

secrets:
  api_tokens:
    file: ./api-tokens.txt
  # `user:password` lines: whom the router admits.
  zenoh_users:
    file: ./zenoh-users.txt
  # A zenoh client config holding the user and password the servers and the replay send.
  zenoh_client:
    file: ./zenoh-client.json5

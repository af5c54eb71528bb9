# A Zenoh router, three farsight servers connected to it as Zenoh clients (one fleet:
# each vehicle is served by one of them, README "Scaling out"), an HTTP load balancer in
# front of them, and a replay job that sends frames through the router. Scouting is off
# everywhere: every node names its endpoints. The router admits only the user of its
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

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
    # The accepted users (`transport/auth/usrpwd/dictionary_file` of router.json5).
    secrets: [zenoh_users]

  server:
    build: { context: .., dockerfile: docker/Dockerfile, target: server }
    depends_on: [zenohd]
    # Three replicas, one fleet: they find each other through the router's liveliness
    # tokens and share the vehicles; HTTP is stateless per frame, so the load balancer
    # may send any request to any of them.
    deploy:
      replicas: 3
    # HTTP binds all interfaces inside the container, so a token is required; only the
    # load balancer's port is published, on the host's loopback. Zenoh logs in to the
    # router with the credentials of `zenoh_client`.
    # farsight-server command (parsed and resolved by the cli::serve tests):
    command: ["serve", "--http-addr", "0.0.0.0:8080", "--api-token-file", "/run/secrets/api_tokens", "--zenoh-mode", "client", "--zenoh-connect", "tcp/zenohd:7447", "--zenoh-config", "/run/secrets/zenoh_client"]
    secrets: [api_tokens, zenoh_client]
    healthcheck:
      # No curl in the slim image: bash's /dev/tcp probes the server's own HTTP port
      # (bash, not CMD-SHELL's /bin/sh, which is dash there and has no /dev/tcp; the
      # probe is run against a real server by tests/tests/e2e_http.rs).
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /readyz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q '200 OK' <&3"]
      interval: 10s

  # Round-robin HTTP over the replicas (Docker's DNS gives nginx every replica's
  # address for `server`), published on the host's loopback only.
  http-lb:
    image: nginx:1.27-alpine
    depends_on:
      server: { condition: service_healthy }
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "127.0.0.1:8080:8080"

  replay:
    build: { context: .., dockerfile: docker/Dockerfile, target: replay }
    depends_on:
      server: { condition: service_healthy }
    # Frames of the synthetic data set by Zenoh request/reply through the router, logged
    # in with the servers' credentials.
    command: ["synth:ds1", "--frames", "20", "--zenoh", "tcp/zenohd:7447", "--zenoh-config", "/run/secrets/zenoh_client", "--mode", "query", "--rate", "10", "--no-progress"]
    secrets: [zenoh_client]
    restart: "no"

secrets:
  api_tokens:
    file: ./api-tokens.txt
  # `user:password` lines: whom the router admits.
  zenoh_users:
    file: ./zenoh-users.txt
  # A zenoh client config holding the user and password the servers and the replay send.
  zenoh_client:
    file: ./zenoh-client.json5

# farsight: server and replay images from one multi-stage build.
#
#   docker build -f docker/Dockerfile --target server -t farsight-server .
#   docker build -f docker/Dockerfile --target replay -t farsight-replay .
#
# Not built on the development machines (no Docker engine there); the commands are the
# ones the tests and `cargo build` run. The build context is the repository root less
# what `.dockerignore` leaves out (target/, .git, the test data, the compose secrets).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p farsight-server \
 && cargo build --release --locked -p farsight-client --bin farsight-replay

FROM debian:bookworm-slim AS base
RUN useradd --system --uid 10001 farsight
USER farsight

FROM base AS server
COPY --from=build /src/target/release/farsight-server /usr/local/bin/farsight-server
EXPOSE 8080 7447
ENTRYPOINT ["farsight-server"]
CMD ["serve"]

FROM base AS replay
COPY --from=build /src/target/release/farsight-replay /usr/local/bin/farsight-replay
ENTRYPOINT ["farsight-replay"]

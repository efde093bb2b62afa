# layup-planner: multi-stage build. From the repository root:
#   docker build -f deploy/Dockerfile -t layup-planner .
# No protoc needed (protos compile with protox); the Swagger UI is vendored in the binary.
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin layup \
 && strip target/release/layup

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/layup --create-home layup
COPY --from=build /src/target/release/layup /usr/local/bin/layup
USER layup
WORKDIR /var/lib/layup
VOLUME ["/var/lib/layup"]
# Listen on all interfaces inside the container: this needs tokens (LAYUP_TOKENS or a config
# file); without tokens the server binds loopback only and is unreachable from outside.
ENV LAYUP_DB=sqlite:///var/lib/layup/layup.db \
    LAYUP_HTTP=0.0.0.0:8080 \
    LAYUP_GRPC=0.0.0.0:50051
EXPOSE 8080 50051
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/layup"]
CMD ["serve"]

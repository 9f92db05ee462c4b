# One image with the service's binaries (reps-server, reps-sim, reps-cli) on Debian bookworm,
# built with the project's own setup script (Debian packages only). Not built in the project's
# CI machine (no container runtime there): see deploy/README.md.
#
#   docker build -f deploy/Dockerfile -t np-reps:latest .
#
# Build stage: deploy/setup.sh installs the -dev packages and builds (Release, -j2) into
# /build, away from any build/ folder copied from the host. The tests are built too; run them
# with `docker build --target build` and `ctest --test-dir /build` if wanted.
FROM debian:bookworm AS build
WORKDIR /src
COPY . .
RUN REPS_BUILD_DIR=/build REPS_CMAKE_ARGS="-DREPS_NATIVE_ARCH=OFF" bash deploy/setup.sh

# Runtime stage: only the shared libraries the binaries need.
FROM debian:bookworm-slim
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libabsl20220623 libsqlite3-0 \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin reps \
    && mkdir -p /data && chown reps /data
COPY --from=build /build/server/reps-server /build/sim/reps-sim /build/client/reps-cli /usr/local/bin/
COPY deploy/experiments /etc/reps/experiments
USER reps
WORKDIR /data
# gRPC and the Prometheus page (/metrics, /healthz) when started with --metrics_port=9090.
EXPOSE 50051 9090
CMD ["reps-server", "--help"]

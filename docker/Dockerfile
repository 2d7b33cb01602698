# Debian 12 image that installs the project's packages with scripts/setup.sh (the one
# package list), then builds and runs the tests.
#   docker build -f docker/Dockerfile -t phonemenet .
FROM debian:bookworm
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends ca-certificates dpkg-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY scripts/setup.sh scripts/setup.sh
RUN bash scripts/setup.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN scripts/test.sh --no-setup
ENTRYPOINT ["/src/build/ci/bin/phonemenet"]

# A CPU image of stereoloc-gym: Debian, Mesa's software renderer (llvmpipe) through EGL.
# It runs the README's main command; the set-up is scripts/setup.sh itself (system
# libraries, .venv, the package with the versions of constraints/ci.txt), so the image
# cannot drift from a machine set up by hand.
#
#   docker build -t stereoloc-gym .
#   docker run --rm -v "$PWD/leaderboard-image:/opt/stereoloc-gym/leaderboard" stereoloc-gym
#
# (podman takes the same two commands.) The leaderboard lands in ./leaderboard-image;
# any other command runs in the same folder, e.g. `docker run --rm stereoloc-gym
# .venv/bin/stereoloc list`.
FROM debian:bookworm-slim

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1

# what scripts/setup.sh expects of "a fresh Debian machine with Python >= 3.11"
RUN apt-get update -qq \
    && apt-get install -y -qq --no-install-recommends python3 python3-venv ca-certificates \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/stereoloc-gym
COPY . .
RUN bash scripts/setup.sh \
    && rm -rf /var/lib/apt/lists/* /root/.cache/pip

CMD [".venv/bin/stereoloc", "bench", "--suite", "quick", "--workers", "2", "--leaderboard", "leaderboard"]

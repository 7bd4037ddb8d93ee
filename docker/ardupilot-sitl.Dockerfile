# ArduPilot Copter SITL, headless, built from ArduPilot's public source at the commit the
# project's tests use (ArduCopter V4.7.0-dev, 90700977c553d2dfd95a305acf1c3e098e4d9477,
# unmodified; ArduPilot is GPLv3). Build from the repository root:
#   docker build -f docker/ardupilot-sitl.Dockerfile -t ftf-ardupilot-sitl .
# UNTESTED: Docker does not run on the machine this project was built on. The build steps are
# ArduPilot's documented ones (./waf configure --board sitl && ./waf copter); the Python
# packages are the ones its Tools/environment_install/install-prereqs-ubuntu.sh installs for a
# SITL build, and may need adjusting for this commit.
FROM ubuntu:22.04 AS build
ARG ARDUPILOT_COMMIT=90700977c553d2dfd95a305acf1c3e098e4d9477
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
        git ca-certificates g++ make python3 python3-pip python3-dev \
    && rm -rf /var/lib/apt/lists/*
RUN pip3 install --no-cache-dir empy==3.3.4 pexpect future
RUN git clone https://github.com/ArduPilot/ardupilot.git /ardupilot \
    && cd /ardupilot && git checkout "$ARDUPILOT_COMMIT" && git submodule update --init --recursive
RUN cd /ardupilot && ./waf configure --board sitl && ./waf copter

FROM ubuntu:22.04
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends gawk \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /ardupilot/build/sitl/bin/arducopter /usr/local/bin/arducopter
COPY --from=build /ardupilot/Tools/autotest/default_params/copter.parm /etc/ardupilot/copter.parm
COPY --from=build /ardupilot/COPYING.txt /usr/share/doc/ardupilot/COPYING.txt
COPY docker/ardupilot-sitl.sh /usr/local/bin/ardupilot-sitl.sh
WORKDIR /sitl
ENTRYPOINT ["/usr/local/bin/ardupilot-sitl.sh"]
CMD ["3", "3"]

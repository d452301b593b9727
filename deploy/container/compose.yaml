# A loopback trial in containers: slave, master and web-status sharing the host's network, as
# the default configs expect (tcp/127.0.0.1:7447 and :7448, HTTP on 127.0.0.1:8080). Not run
# on the development machine (no container runtime); see deploy/README.md.
#
#   docker compose -f deploy/container/compose.yaml up
x-station: &station
  image: telehaptic
  build:
    context: ../..
    dockerfile: deploy/container/Dockerfile
  network_mode: host
  # What the systemd units set with LimitRTPRIO / LimitMEMLOCK, plus the capability to use them.
  cap_add: [SYS_NICE, IPC_LOCK]
  ulimits:
    rtprio: 90
    memlock: -1
  stop_signal: SIGINT
  stop_grace_period: 10s
  environment:
    # The site's operator key, shared with web-status: only commands signed with it
    # acknowledge or start a station (docs/safety.md).
    TELEHAPTIC_OPERATOR_KEY: /var/lib/telehaptic/keys/operator.key
  volumes:
    - recordings:/var/lib/telehaptic/recordings
    - keys:/var/lib/telehaptic/keys

services:
  slave:
    <<: *station
    command: ["slave-station", "--config", "/etc/telehaptic/slave.toml", "--trial", "compose", "--seconds", "3600"]
  master:
    <<: *station
    depends_on: [slave]
    command: ["master-station", "--config", "/etc/telehaptic/master.toml", "--trial", "compose", "--seconds", "3600"]
  web-status:
    image: telehaptic
    network_mode: host
    depends_on: [slave, master]
    environment:
      # At least 16 characters; put a real one in a .env file next to this one.
      TELEHAPTIC_WEB_TOKEN: ${TELEHAPTIC_WEB_TOKEN:?set TELEHAPTIC_WEB_TOKEN}
      TELEHAPTIC_OPERATOR_KEY: /var/lib/telehaptic/keys/operator.key
    volumes:
      - keys:/var/lib/telehaptic/keys
    command: ["web-status", "--config", "/etc/telehaptic/web-status.toml"]

volumes:
  recordings:
  keys:

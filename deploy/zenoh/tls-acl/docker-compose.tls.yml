# TLS + access-control variant of the stack: every link is mutually
# authenticated TLS and only the controllers may publish on cmd/**.
#
#   deploy/zenoh/tls-acl/gen-certs.sh        # CA + one certificate per service (not committed)
#                                            # (MOBMAN_TLS_CERTS: another folder of gen-certs.sh output)
#   docker-compose -f docker-compose.yml -f deploy/zenoh/tls-acl/docker-compose.tls.yml up
#
# Each service mounts the CA and its own certificate (CN = service name) at
# /tls; the router reads the CN to apply deploy/zenoh/tls-acl/router.json5's ACL.
# The router stays published on 127.0.0.1:$MOBMAN_ROUTER_PORT, now speaking
# TLS: host tools need a certificate too (certs/monitor with
# deploy/zenoh/tls-acl/client.json5, connect tls/localhost:PORT).
version: "2.4"

x-tls-env: &tls-env
  MOBMAN_ROBOT: ${MOBMAN_ROBOT:-mm1}
  MOBMAN_SCENARIO: ${MOBMAN_SCENARIO:-shared/scenarios/paper.toml}
  MOBMAN_TIME_MODE: ${MOBMAN_TIME_MODE:-realtime}
  ZENOH_CONFIG: /app/deploy/zenoh/tls-acl/client.json5
  ZENOH_MODE: client
  ZENOH_CONNECT: tls/router:7447

services:
  router:
    command: >-
      mobman router --zenoh-config deploy/zenoh/tls-acl/router.json5 --listen tls/0.0.0.0:7447
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/router:/tls/router:ro

  localization:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/localization:/tls/self:ro

  perception:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/perception:/tls/self:ro

  platform_control:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/platform_control:/tls/self:ro

  arm_control:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/arm_control:/tls/self:ro

  coordinator:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/coordinator:/tls/self:ro

  evaluator:
    # a listener: it uses the read-only monitor certificate
    environment: *tls-env
    volumes:
      - ./runs:/runs
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/monitor:/tls/self:ro

  sim:
    environment: *tls-env
    volumes:
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/ca.pem:/tls/ca.pem:ro
      - ${MOBMAN_TLS_CERTS:-./deploy/zenoh/tls-acl/certs}/sim:/tls/self:ro

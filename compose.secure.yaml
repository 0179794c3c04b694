# Zenoh secured, opt-in: TLS to the router (clients verify its certificate against the deployment's
# CA), user/password login for every process, and the router's access control (a robot publishes only
# its own actor/{id}/* keys, only the learner publishes weights, only the api and learner commands).
#
#   STEADY_ADMIN_TOKEN=change-me docker compose -f compose.yaml -f compose.secure.yaml up --build
#
# A one-shot `certs` service issues the secrets on the first `up` (deploy/compose_certs.sh, with
# steady-certs) into one volume per service; the api serves HTTPS with a certificate of the same CA
# (https://127.0.0.1:8000, trust the `secrets-ca` volume's ca.pem) and hands each robot its Zenoh
# password at registration, over that HTTPS: robots and setup verify the api against the CA. Robots are named worker-0, worker-1, ... by their replica number: the users the
# certificates were issued for (8 by default). See docs/deployment.md.

x-secrets-ready: &secrets-ready
  certs:
    condition: service_completed_successfully

services:
  certs:
    image: steady-router
    init: true
    entrypoint: ["/app/deploy/compose_certs.sh"]
    command: []
    environment:
      STEADY_ROBOTS: ${STEADY_ROBOTS:-8}  # robot users worker-0 .. worker-{N-1}
    volumes:
      - secrets-ca:/secrets/ca
      - secrets-router:/secrets/router
      - secrets-api:/secrets/api
      - secrets-learner:/secrets/learner
      - secrets-robot:/secrets/robot
    restart: "no"

  router:
    environment:
      STEADY_ZENOH_SECURITY: /secrets/router
    volumes:
      - secrets-router:/secrets/router:ro
    depends_on:
      <<: *secrets-ready

  api:
    environment:
      STEADY_ZENOH_SECURITY: /secrets/api
      STEADY_TLS_CERT: /secrets/api/https-cert.pem
      STEADY_TLS_KEY: /secrets/api/https-key.pem
    volumes:
      - secrets-api:/secrets/api:ro
    healthcheck:
      test:
        - CMD
        - python3
        - -c
        - "import ssl, urllib.request; urllib.request.urlopen('https://localhost:8000/readyz', timeout=4,
          context=ssl.create_default_context(cafile='/secrets/api/ca.pem'))"

  setup:
    environment:
      STEADY_API_URL: https://api:8000
      STEADY_API_CA: /secrets/robot/ca.pem
      # the robots' token may register only as the users steady-certs issued: worker-0 .. worker-{N-1}
      STEADY_ROBOT_POOL: worker-
      STEADY_ROBOTS: ${STEADY_ROBOTS:-8}
    volumes:
      - secrets-robot:/secrets/robot:ro

  learner:
    environment:
      STEADY_ZENOH_SECURITY: /secrets/learner
    volumes:
      - secrets-learner:/secrets/learner:ro

  robot:
    environment:
      STEADY_API_URL: https://api:8000  # verified against /secrets/robot/ca.pem
      STEADY_ZENOH_SECURITY: /secrets/robot
      STEADY_ROBOT_PREFIX: worker-
    volumes:
      - secrets-robot:/secrets/robot:ro

volumes:
  secrets-ca:
  secrets-router:
  secrets-api:
  secrets-learner:
  secrets-robot:

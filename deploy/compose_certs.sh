#!/bin/sh
# compose.secure.yaml's one-shot `certs` service: the deployment's CA, the router's certificate and
# every Zenoh user's password, the api's HTTPS certificate (steady-certs), each service's folder written into a volume of its own,
# so that a container sees only its own secrets (the CA key stays in the `secrets-ca` volume, which
# no other service mounts). Runs once: when /secrets/ca/ca.pem exists it leaves everything as it is.
set -eu
if [ -s /secrets/ca/ca.pem ]; then
    echo "compose_certs: the deployment's secrets exist (docker compose down -v issues new ones)"
    exit 0
fi
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
python3 -m steady_shared.zenoh.certs "$out/s" --robots "${STEADY_ROBOTS:-8}" --evaluators 1 \
    --router-name router --router-name localhost --router-name 127.0.0.1 \
    --api-name api --api-name localhost --api-name 127.0.0.1
for role in router api learner robot ca; do  # ca last: its presence means "done"
    cp -R "$out/s/$role/." "/secrets/$role/"
done
echo "compose_certs: issued the CA, the router's certificate and the Zenoh users' passwords"

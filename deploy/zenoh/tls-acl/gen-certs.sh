#!/usr/bin/env bash
# Generate the TLS material of the access-control example with openssl:
# a throw-away CA, the router's server certificate, one client certificate
# per service (common name = service name, which is what the router's ACL
# matches), and an "intruder" client signed by a different CA.
# Private keys are generated here, at deploy/test time, and never committed
# (certs/ is in .gitignore and .dockerignore).
#
# Usage: gen-certs.sh [OUT_DIR]   (default: deploy/zenoh/tls-acl/certs)
# Layout: OUT_DIR/ca.pem, OUT_DIR/<name>/{cert.pem,key.pem}
set -euo pipefail

out="${1:-$(cd "$(dirname "$0")" && pwd)/certs}"
days=30
clients=(sim localization perception platform_control arm_control coordinator camera schunk_pg70
         segway_rmp sick_lms kuka_fri monitor operator)
mkdir -p "$out"
umask 077

openssl_quiet() { openssl "$@" 2>/dev/null; }

make_ca() {  # dir name
    mkdir -p "$1"
    openssl_quiet req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$1/ca-key.pem" -out "$1/ca.pem" -days "$days" -subj "/CN=$2"
}

make_cert() {  # ca_dir name dir san
    local ca_dir="$1" name="$2" dir="$3" san="$4"
    mkdir -p "$dir"
    openssl_quiet req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -keyout "$dir/key.pem" -out "$dir/req.csr" -subj "/CN=$name"
    printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' \
        "$san" > "$dir/ext.cnf"
    openssl_quiet x509 -req -in "$dir/req.csr" -CA "$ca_dir/ca.pem" -CAkey "$ca_dir/ca-key.pem" \
        -CAcreateserial -out "$dir/cert.pem" -days "$days" -extfile "$dir/ext.cnf"
    rm -f "$dir/req.csr" "$dir/ext.cnf"
}

make_ca "$out/.ca" "mobman example CA"
cp "$out/.ca/ca.pem" "$out/ca.pem"
make_cert "$out/.ca" router "$out/router" "DNS:router,DNS:localhost,IP:127.0.0.1"
for name in "${clients[@]}"; do
    make_cert "$out/.ca" "$name" "$out/$name" "DNS:$name"
done
# Same common name as a controller, but signed by a CA the router does not trust.
make_ca "$out/.rogue-ca" "rogue CA"
make_cert "$out/.rogue-ca" arm_control "$out/intruder" "DNS:intruder"
# Certificates are public; keys stay readable by their owner only (the
# containers run as root, the owner of the bind-mounted files).
chmod 0755 "$out" "$out"/*/
chmod 0644 "$out"/ca.pem "$out"/*/cert.pem
chmod 0600 "$out"/*/key.pem
echo "gen-certs: CA, router and ${#clients[@]} client certificates in $out"

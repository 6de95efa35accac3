#!/usr/bin/env bash
# Make (or renew) the certificates of a vehicle's secure Zenoh network with openssl.
#
#   deploy/certs/make-certs.sh [-o DIR] [-d DAYS] [--new-ca] [NAME ...]
#
# DIR (default: the directory of this script) receives:
#   ca.pem / ca-key.pem           the certificate authority (made once; --new-ca replaces it)
#   NAME.pem / NAME-key.pem       one certificate per identity, CN = NAME, signed by the CA
# NAMEs default to: router slopemap perception. The common name is the identity that the
# router's access_control policy names (cert_common_names), so the names are contract:
#   router      the zenohd router (server side of every TLS link, and router-to-router links)
#   slopemap    the slope-mapping service: the only identity that may publish {ns}/slope_map/**
#   perception  the vehicle's perception (or the ROS 2 bridge carrying it): the only identity
#               that may publish the inputs {ns}/ground_cloud and {ns}/pose
# Any other NAME (e.g. "operator") gets a certificate that may connect and read, nothing more.
#
# Every certificate carries the subject alternative names in $CERT_SANS (default
# "DNS:localhost,IP:127.0.0.1") plus DNS:NAME, so the router can be reached by that name.
# Keys are EC P-256 in PKCS#8, readable only by the owner. Private keys never go into git
# (the .gitignore beside this script); copy them to the vehicle out of band.
#
# Renewing: run again with the same DIR; leaf certificates are replaced, the CA is kept, so
# peers that trust ca.pem accept the new certificates. Then restart the containers (a link's
# certificate is read when the link is made).
set -euo pipefail

out="$(cd "$(dirname "$0")" && pwd)"
days=365
ca_days=3650
new_ca=0
names=()
while [ $# -gt 0 ]; do
  case "$1" in
    -o|--out) out="$2"; shift 2 ;;
    -d|--days) days="$2"; shift 2 ;;
    --new-ca) new_ca=1; shift ;;
    -h|--help) sed -n '2,27p' "$0"; exit 0 ;;
    -*) echo "make-certs.sh: unknown option $1" >&2; exit 2 ;;
    *) names+=("$1"); shift ;;
  esac
done
[ ${#names[@]} -gt 0 ] || names=(router slopemap perception)
sans="${CERT_SANS:-DNS:localhost,IP:127.0.0.1}"

mkdir -p "$out"
umask 077
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

if [ "$new_ca" = 1 ] || [ ! -s "$out/ca.pem" ] || [ ! -s "$out/ca-key.pem" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca-key.pem" 2>/dev/null
  cat >"$tmp/ca.ext" <<CAEXT
[req]
distinguished_name = dn
prompt = no
[dn]
CN = slopemap-ca
[v3_ca]
basicConstraints = critical, CA:TRUE
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
CAEXT
  openssl req -x509 -new -key "$out/ca-key.pem" -sha256 -days "$ca_days" \
    -config "$tmp/ca.ext" -extensions v3_ca -out "$out/ca.pem"
  echo "made CA: $out/ca.pem"
fi

for name in "${names[@]}"; do
  case "$name" in
    *[!A-Za-z0-9._-]*|"") echo "make-certs.sh: bad name '$name'" >&2; exit 2 ;;
  esac
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$tmp/$name-key.pem" 2>/dev/null
  cat >"$tmp/$name.ext" <<LEAFEXT
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = serverAuth, clientAuth
subjectAltName = DNS:$name,$sans
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
LEAFEXT
  openssl req -new -key "$tmp/$name-key.pem" -subj "/CN=$name" -out "$tmp/$name.csr"
  openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" \
    -CAcreateserial -CAserial "$tmp/ca.srl" -sha256 -days "$days" -extfile "$tmp/$name.ext" \
    -out "$tmp/$name.pem" 2>/dev/null
  # replace both files only once both exist, so a failed run leaves the old pair in place
  mv -f "$tmp/$name-key.pem" "$out/$name-key.pem"
  mv -f "$tmp/$name.pem" "$out/$name.pem"
  chmod 0644 "$out/$name.pem"
  echo "made $name: $out/$name.pem (CN=$name, $days days)"
done
chmod 0644 "$out/ca.pem"

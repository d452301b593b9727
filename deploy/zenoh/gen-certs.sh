#!/usr/bin/env bash
# Generates a lab certificate authority and the certificates of a Telehaptic deployment, for
# Zenoh's TLS with mutual authentication (and the access control that matches their names).
#
#   deploy/zenoh/gen-certs.sh OUT_DIR [--ca-name NAME] [--days N] [--san NAME=SAN,SAN...]
#
# Writes into OUT_DIR (created, mode 0700):
#   ca.pem, ca.key                    the lab CA (keep ca.key offline once the certs are made)
#   <name>.pem, <name>.key            for router-a, router-b, master, slave, web-status
# Every certificate's common name is its <name>: Zenoh's access control matches it
# (`cert_common_names` in router-*.json5), so a station can be held to its own keys. Each has
# the subject alternative names DNS:<name>, DNS:<name>.lab, DNS:localhost and IP:127.0.0.1, plus
# what `--san` adds (a router listening on 10.77.1.1: `--san router-a=IP:10.77.1.1`); a client
# checks the router's name against them (`verify_name_on_connect`). Keys are ECDSA P-256
# (PKCS#8), certificates X.509 v3 with the key usages rustls requires. An existing OUT_DIR/ca.key
# is reused, so more certificates can be issued by the same CA later; nothing else is
# overwritten unless --force is given.
set -euo pipefail

usage() { sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
[ $# -ge 1 ] || usage 2
case "$1" in -h|--help) usage 0 ;; esac
out=$1; shift
ca_name="Telehaptic lab CA"
days=825
force=0
declare -A extra_san=()
while [ $# -gt 0 ]; do
  case "$1" in
    --ca-name) ca_name=$2; shift 2 ;;
    --days) days=$2; shift 2 ;;
    --san) extra_san[${2%%=*}]=${2#*=}; shift 2 ;;
    --force) force=1; shift ;;
    -h|--help) usage 0 ;;
    *) echo "gen-certs: unknown option $1" >&2; usage 2 ;;
  esac
done
command -v openssl >/dev/null || { echo "gen-certs: openssl is needed (apt-get install openssl)" >&2; exit 1; }
for name in "${!extra_san[@]}"; do
  case "$name" in router-a|router-b|master|slave|web-status) ;; *)
    echo "gen-certs: --san for unknown name $name (router-a, router-b, master, slave, web-status)" >&2; exit 2 ;;
  esac
done

mkdir -p "$out"
chmod 700 "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; chmod 600 "$1"; }

if [ ! -f "$out/ca.key" ]; then
  key "$out/ca.key"
  openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=$ca_name" \
    -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -addext "subjectKeyIdentifier=hash" \
    -out "$out/ca.pem"
  echo "gen-certs: new CA \"$ca_name\" in $out/ca.pem"
else
  echo "gen-certs: reusing the CA in $out/ca.pem"
fi

for name in router-a router-b master slave web-status; do
  if [ -f "$out/$name.pem" ] && [ "$force" -eq 0 ]; then
    echo "gen-certs: $out/$name.pem exists (--force to reissue)"
    continue
  fi
  san="DNS:$name,DNS:$name.lab,DNS:localhost,IP:127.0.0.1"
  [ -n "${extra_san[$name]:-}" ] && san="$san,${extra_san[$name]}"
  key "$out/$name.key"
  openssl req -new -key "$out/$name.key" -subj "/CN=$name" -out "$tmp/$name.csr"
  cat > "$tmp/$name.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$san
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
EXT
  openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -CAserial "$tmp/ca.srl" -days "$days" -sha256 -extfile "$tmp/$name.ext" \
    -out "$out/$name.pem" 2>/dev/null
  openssl verify -CAfile "$out/ca.pem" "$out/$name.pem" >/dev/null
  echo "gen-certs: $out/$name.pem (CN=$name; $san)"
done

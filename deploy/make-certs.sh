#!/usr/bin/env bash
# Certificates for a swarm under the mutual-TLS + access-control profile (zenoh-tls-acl.json5).
#
#   deploy/make-certs.sh OUT_DIR uav1 uav2 uav3 [--monitor monitor] [--outsider intruder]
#
# Makes one private CA (OUT_DIR/ca.pem, ca.key: keep the key offline) and, per name, an EC
# P-256 key and a certificate with CN=<name>, usable as TLS server and client, valid for
# localhost, 127.0.0.1 and <name>: OUT_DIR/<name>/agent.pem and agent.key. For each member and
# monitor it also writes OUT_DIR/<name>/zenoh.json5: the profile with this name's files and the
# swarm's members filled in, ready for `skyrelay agent --zenoh-config`. An --outsider gets a
# certificate from the same CA whose name the profile does not list (for tests: TLS accepts it,
# access control must refuse what it publishes), and a profile with its files.
set -euo pipefail

usage() { echo "usage: $0 OUT_DIR MEMBER... [--monitor NAME] [--outsider NAME]" >&2; exit 2; }
[ $# -ge 2 ] || usage
out=$1; shift
members=() monitors=() outsiders=()
while [ $# -gt 0 ]; do
  case $1 in
    --monitor) [ $# -ge 2 ] || usage; monitors+=("$2"); shift 2 ;;
    --outsider) [ $# -ge 2 ] || usage; outsiders+=("$2"); shift 2 ;;
    -*) usage ;;
    *) members+=("$1"); shift ;;
  esac
done
[ ${#members[@]} -ge 1 ] || usage
for name in "${members[@]}" "${monitors[@]}" "${outsiders[@]}"; do
  [[ $name =~ ^[A-Za-z0-9_.-]{1,64}$ ]] || { echo "$0: bad name '$name'" >&2; exit 2; }
done
here=$(cd "$(dirname "$0")" && pwd)
days=${SKYRELAY_CERT_DAYS:-825}
mkdir -p "$out"
out=$(cd "$out" && pwd)

if [ ! -f "$out/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
    -subj "/CN=skyrelay swarm CA" -keyout "$out/ca.key" -out "$out/ca.pem" 2>/dev/null
  chmod 600 "$out/ca.key"
fi

json_list() { local IFS=,; local q=("${@/#/\"}"); q=("${q[@]/%/\"}"); echo "[${q[*]}]"; }
member_list=$(json_list "${members[@]}")
monitor_list=$(json_list "${monitors[@]:-monitor}")

issue() {
  local name=$1 dir="$out/$1"
  mkdir -p "$dir"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$name" \
    -keyout "$dir/agent.key" -out "$dir/agent.csr" 2>/dev/null
  printf '%s\n' "basicConstraints=CA:FALSE" "keyUsage=digitalSignature,keyAgreement" \
    "extendedKeyUsage=serverAuth,clientAuth" \
    "subjectAltName=DNS:localhost,DNS:$name,IP:127.0.0.1" > "$dir/ext.cnf"
  openssl x509 -req -in "$dir/agent.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -days "$days" -extfile "$dir/ext.cnf" -out "$dir/agent.pem" 2>/dev/null
  rm -f "$dir/agent.csr" "$dir/ext.cnf"
  chmod 600 "$dir/agent.key"
}

profile() {
  local name=$1
  sed -e "s|/etc/skyrelay/tls/ca.pem|$out/ca.pem|" \
      -e "s|/etc/skyrelay/tls/agent.pem|$out/$name/agent.pem|g" \
      -e "s|/etc/skyrelay/tls/agent.key|$out/$name/agent.key|g" \
      -e "s|\"cert_common_names\": \[\"uav1\", \"uav2\", \"uav3\"\]|\"cert_common_names\": $member_list|" \
      -e "s|\"cert_common_names\": \[\"monitor\"\]|\"cert_common_names\": $monitor_list|" \
      "$here/zenoh-tls-acl.json5" > "$out/$name/zenoh.json5"
}

for name in "${members[@]}" "${monitors[@]}"; do issue "$name"; profile "$name"; done
for name in "${outsiders[@]}"; do issue "$name"; profile "$name"; done  # its own view only
echo "certificates in $out: CA ca.pem; ${members[*]} ${monitors[*]} ${outsiders[*]}"

#!/usr/bin/env bash
# Make the certificates and passwords of a passive-teleop site (secure Zenoh profile).
#
#   make-certs.sh [-o OUTDIR] [-s ROUTER_NAME]... [-d DAYS] [-f] [CLIENT...]
#
# Writes into OUTDIR (default: ${XDG_CONFIG_HOME:-~/.config}/teleop/pki, never the repository):
#   ca.pem, ca.key          the site CA (keep ca.key offline; every host needs ca.pem)
#   router.pem, router.key  the router's server certificate: SAN DNS:localhost, IP:127.0.0.1
#                           and every -s NAME (a DNS name, or an IPv4 address)
#   CLIENT.pem, CLIENT.key  one client certificate per CLIENT, CN=CLIENT (default: master slave)
#   users.txt               the router's user/password dictionary, "CLIENT:PASSWORD" per line
#
# Re-running with an existing CA reuses it and only adds what is missing (new clients, their
# passwords), so a site can grow; -f starts over with a new CA, which invalidates every
# certificate issued before.
set -euo pipefail

usage() {
    sed -n '3,4p' "$0" | sed 's/^# \{0,1\}//' >&2
    echo "see the header of $0 for details" >&2
    exit 2
}

out="${XDG_CONFIG_HOME:-$HOME/.config}/teleop/pki"
days=825
force=0
router_names=()
while getopts "o:s:d:fh" opt; do
    case "$opt" in
        o) out="$OPTARG" ;;
        s) router_names+=("$OPTARG") ;;
        d) days="$OPTARG" ;;
        f) force=1 ;;
        *) usage ;;
    esac
done
shift $((OPTIND - 1))
clients=("$@")
[ ${#clients[@]} -gt 0 ] || clients=(master slave)

command -v openssl >/dev/null || { echo "make-certs.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
[[ "$days" =~ ^[1-9][0-9]*$ ]] || { echo "make-certs.sh: -d DAYS must be a positive integer, got '$days'" >&2; exit 2; }
for c in "${clients[@]}"; do
    if ! [[ "$c" =~ ^[A-Za-z0-9_-]{1,64}$ ]] || [[ "$c" =~ ^(ca|router|users)$ ]]; then
        echo "make-certs.sh: client name '$c' must be 1..64 of [A-Za-z0-9_-] and not ca/router/users" >&2
        exit 2
    fi
done
san="DNS:localhost,IP:127.0.0.1"
for n in "${router_names[@]}"; do
    if [[ "$n" =~ ^[0-9]+\.[0-9]+\.[0-9]+\.[0-9]+$ ]]; then
        san="$san,IP:$n"
    elif [[ "$n" =~ ^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$ ]]; then
        san="$san,DNS:$n"
    else
        echo "make-certs.sh: router name '$n' is neither a DNS name nor an IPv4 address" >&2
        exit 2
    fi
done

umask 077
mkdir -p "$out"
if git -C "$out" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    echo "make-certs.sh: warning: $out is inside a git work tree; never commit keys or users.txt" >&2
fi
if [ "$force" = 1 ]; then
    rm -f "$out"/*.pem "$out"/*.key "$out"/users.txt
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

newkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
serial() { echo "0x$(openssl rand -hex 15)"; }

# issue NAME CN EXTENSIONS: a key and a certificate signed by the site CA
issue() {
    local name="$1" cn="$2" ext="$3"
    if [ -f "$out/$name.pem" ] && [ -f "$out/$name.key" ]; then
        echo "kept    $out/$name.pem (CN=$cn)"
        return
    fi
    newkey "$out/$name.key"
    openssl req -new -key "$out/$name.key" -subj "/CN=$cn" -out "$tmp/$name.csr"
    printf '%s\n' "$ext" >"$tmp/$name.ext"
    openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -set_serial "$(serial)" -days "$days" -sha256 -extfile "$tmp/$name.ext" \
        -out "$out/$name.pem" 2>/dev/null
    echo "issued  $out/$name.pem (CN=$cn)"
}

if [ -f "$out/ca.pem" ] && [ -f "$out/ca.key" ]; then
    echo "reusing $out/ca.pem ($(openssl x509 -in "$out/ca.pem" -noout -subject))"
else
    rm -f "$out"/*.pem "$out"/*.key  # certificates of another CA would not verify
    newkey "$out/ca.key"
    openssl req -new -x509 -key "$out/ca.key" -subj "/CN=passive-teleop site CA" \
        -days "$days" -sha256 -set_serial "$(serial)" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
    echo "created $out/ca.pem"
fi

leaf="basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment"
# A changed list of router names needs a new router certificate.
if [ -f "$out/router.pem" ]; then
    have="$(openssl x509 -in "$out/router.pem" -noout -ext subjectAltName 2>/dev/null | tail -n +2 | tr -d ' ')"
    want="$(echo "$san" | sed 's/IP:/IPAddress:/g')"
    if [ "$have" != "$want" ]; then
        rm -f "$out/router.pem" "$out/router.key"
    fi
fi
issue router router "$leaf
extendedKeyUsage=serverAuth
subjectAltName=$san"
for c in "${clients[@]}"; do
    issue "$c" "$c" "$leaf
extendedKeyUsage=clientAuth"
done

touch "$out/users.txt"
for c in "${clients[@]}"; do
    if ! grep -q "^$c:" "$out/users.txt"; then
        echo "$c:$(openssl rand -hex 16)" >>"$out/users.txt"
        echo "added   $c to $out/users.txt"
    fi
done
chmod 600 "$out"/*.key "$out/users.txt"
chmod 644 "$out"/*.pem
echo "router certificate names: $san"

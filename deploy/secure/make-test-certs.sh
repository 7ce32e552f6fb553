#!/bin/sh
# Make a throw-away test CA and one certificate per host/role, for TLS on every link.
#
#   deploy/secure/make-test-certs.sh OUT_DIR [NAME[=SAN,SAN...]]...
#
# OUT_DIR gets ca.pem/ca.key and, for each NAME, NAME.pem/NAME.key signed by the CA
# (ECDSA P-256, valid 2 days). Each certificate's subject CN is NAME and its
# subjectAltNames are localhost, 127.0.0.1, ::1 plus the SANs given (IP addresses or DNS
# names), since zenoh checks the name it connected to against them. With no NAME:
# "router" only. Test material only: never commit the output, never use it in production.
set -eu
if [ $# -lt 1 ]; then
    echo "usage: $0 OUT_DIR [NAME[=SAN,SAN...]]..." >&2
    exit 2
fi
out=$1
shift
[ $# -gt 0 ] || set -- router
command -v openssl >/dev/null || { echo "$0: openssl is needed" >&2; exit 3; }
mkdir -p "$out"
umask 077
days=2
if [ ! -f "$out/ca.pem" ]; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$out/ca.key" -out "$out/ca.pem" -days "$days" \
        -subj "/CN=rtmba test CA" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
for spec in "$@"; do
    name=${spec%%=*}
    extra=""
    if [ "$spec" != "$name" ]; then
        extra=${spec#*=}
    fi
    sans="DNS:localhost,IP:127.0.0.1,IP:::1"
    old_ifs=$IFS
    IFS=,
    for san in $extra; do
        case $san in
            *[!0-9.:a-fA-F]*) sans="$sans,DNS:$san" ;;
            *) sans="$sans,IP:$san" ;;
        esac
    done
    IFS=$old_ifs
    ext="$out/$name.ext"
    printf '%s\n' "basicConstraints=critical,CA:FALSE" \
        "keyUsage=critical,digitalSignature,keyEncipherment" \
        "extendedKeyUsage=serverAuth,clientAuth" \
        "subjectAltName=$sans" > "$ext"
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$out/$name.key" -out "$out/$name.csr" -subj "/CN=$name" 2>/dev/null
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -CAcreateserial -out "$out/$name.pem" -days "$days" -extfile "$ext" 2>/dev/null
    rm -f "$out/$name.csr" "$ext"
done
rm -f "$out/ca.srl"
echo "$out: ca.pem and $(for s in "$@"; do printf '%s.pem ' "${s%%=*}"; done)"

#!/usr/bin/env bash
# Makes a lab CA and, signed by it, a certificate, key and password for every identity
# of deploy/zenoh/router-lab.json5: the router, and per instrument its sorter, its
# acquisition and its gate, plus one monitor. Needs only the openssl CLI (1.1.1 or 3.x).
#
#   deploy/zenoh/make-lab-certs.sh [-o DIR] [-i INSTRUMENT]... [-r ROUTER_HOST]... [-d DAYS]
#
#   -o DIR          where to write (default ./lab-tls); made mode 0700
#   -i INSTRUMENT   instrument id, as in the scene config (repeatable; default rtdc1)
#   -r ROUTER_HOST  the router's address or DNS name as clients write it in
#                   tls/HOST:PORT (repeatable; default 127.0.0.1 and localhost); the
#                   clients check the router's certificate against it
#   -d DAYS         validity of the leaf certificates (default 825; the CA: 3650)
#
# Writes into DIR:
#   ca.pem ca.key          the lab CA (keep ca.key offline once the certificates exist)
#   router.pem router.key  the router's certificate (subjectAltName = the -r hosts)
#   NAME.pem NAME.key      for NAME in sorter-I, acquisition-I, gate-I (each -i I), monitor:
#                          the certificate's common name is NAME, the identity the
#                          router's access control knows
#   NAME.password          NAME's zenoh password (random; first line of the file)
#   passwords.txt          the router's user/password dictionary (NAME:password lines)
# Keys and passwords are mode 0600. Run it again with a new -i to add an instrument: an
# existing CA and existing identities are kept (delete a NAME.* to renew it).
set -euo pipefail

out=./lab-tls
days=825
instruments=()
hosts=()
while getopts "o:i:r:d:h" opt; do
    case "$opt" in
        o) out=$OPTARG ;;
        i) instruments+=("$OPTARG") ;;
        r) hosts+=("$OPTARG") ;;
        d) days=$OPTARG ;;
        h) sed -n '2,25p' "$0"; exit 0 ;;
        *) sed -n '2,25p' "$0" >&2; exit 2 ;;
    esac
done
[ ${#instruments[@]} -gt 0 ] || instruments=(rtdc1)
[ ${#hosts[@]} -gt 0 ] || hosts=(127.0.0.1 localhost)
for i in "${instruments[@]}"; do
    if ! [[ $i =~ ^[A-Za-z0-9._-]+$ ]]; then
        echo "make-lab-certs: instrument id '$i': use ASCII letters, digits, '-', '_', '.'" >&2
        exit 2
    fi
done
command -v openssl >/dev/null || { echo "make-lab-certs: openssl not found" >&2; exit 1; }

umask 077
mkdir -p "$out"
chmod 700 "$out"
cd "$out"

serial() { echo "0x$(openssl rand -hex 16)"; }

if [ ! -f ca.pem ]; then
    openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout ca.key -out ca.pem -days 3650 -set_serial "$(serial)" \
        -subj "/O=guvsort lab/CN=guvsort lab CA" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    echo "made the lab CA: $out/ca.pem"
fi

# leaf NAME SAN: a certificate for NAME (CN) signed by the CA.
leaf() {
    local name=$1 san=$2
    if [ -f "$name.pem" ]; then
        echo "kept $out/$name.pem"
        return
    fi
    openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$name.key" -out "$name.csr" -subj "/O=guvsort lab/CN=$name" 2>/dev/null
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=serverAuth,clientAuth"
        echo "subjectAltName=$san"
    } >"$name.ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -set_serial "$(serial)" \
        -days "$days" -sha256 -extfile "$name.ext" -out "$name.pem" 2>/dev/null
    rm -f "$name.csr" "$name.ext"
    openssl verify -CAfile ca.pem "$name.pem" >/dev/null
    echo "made $out/$name.pem"
}

router_san=""
for h in "${hosts[@]}"; do
    if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then entry="IP:$h"; else entry="DNS:$h"; fi
    router_san=${router_san:+$router_san,}$entry
done
leaf router "$router_san"

names=(monitor)
for i in "${instruments[@]}"; do
    names+=("sorter-$i" "acquisition-$i" "gate-$i")
done
for n in "${names[@]}"; do
    leaf "$n" "DNS:$n"
    if [ ! -f "$n.password" ]; then
        openssl rand -hex 24 >"$n.password"
    fi
done

# The router's dictionary: every identity's current password.
: >passwords.txt.tmp
for f in *.password; do
    echo "${f%.password}:$(head -n1 "$f")" >>passwords.txt.tmp
done
mv passwords.txt.tmp passwords.txt
chmod 600 ./*.key ./*.password passwords.txt
chmod 644 ./*.pem
echo "wrote $out/passwords.txt (the router's usrpwd dictionary_file)"

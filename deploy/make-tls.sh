#!/usr/bin/env bash
# A self-signed certificate authority and a server certificate for the broker's TLS listener,
# for testing and small deployments (one hub, a few homes). A public or company CA is the better
# choice where one exists; this is the recipe for where none does.
#
#   deploy/make-tls.sh OUTDIR NAME [NAME ...]
#
# NAME: the host names and IP addresses the clients will connect to (the first is the
# certificate's CN; all go into its subjectAltName, which is what clients check), e.g.
#   deploy/make-tls.sh /etc/mosquitto/certs hub.local 192.168.1.20 localhost 127.0.0.1
#
# Writes OUTDIR/ca.crt (give it to every client: paho tls_set(ca_certs=...), hub.toml ca_file,
# mosquitto_sub --cafile), ca.key (needed only to sign the next server certificate: keep it safe,
# off the hub), server.crt and server.key (mosquitto.conf certfile/keyfile). An existing
# OUTDIR/ca.key and ca.crt are reused, so running it again renews the server certificate (other
# names, a new expiry) without touching the CA file the clients hold.
# Keys are written mode 600 (server.key 640, group mosquitto, where that group exists).
# Validity in days: CA_DAYS (default 3650), SERVER_DAYS (default 825).
set -euo pipefail

if [ $# -lt 2 ]; then
    echo "usage: $0 OUTDIR NAME [NAME ...]   (host names and IP addresses of the broker)" >&2
    exit 2
fi
out=$1
shift
cn=$1
ca_days=${CA_DAYS:-3650}
server_days=${SERVER_DAYS:-825}
command -v openssl >/dev/null || { echo "$0: openssl not found (apt-get install openssl)" >&2; exit 1; }

san=""
for name in "$@"; do
    if [[ $name =~ ^[0-9]+(\.[0-9]+){3}$ || $name == *:* ]]; then
        entry="IP:$name"
    elif [[ $name =~ ^[A-Za-z0-9*]([A-Za-z0-9.-]*[A-Za-z0-9])?$ ]]; then
        entry="DNS:$name"
    else
        echo "$0: '$name' is neither a host name nor an IP address" >&2
        exit 2
    fi
    san="${san:+$san,}$entry"
done

mkdir -p "$out"
umask 077
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

if [ -f "$out/ca.key" ] && [ -f "$out/ca.crt" ]; then
    echo "reusing the CA in $out/ca.crt"
else
    openssl req -x509 -new -newkey rsa:3072 -nodes -sha256 -days "$ca_days" \
        -subj "/CN=limbkin hub CA" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -keyout "$out/ca.key" -out "$out/ca.crt" 2>/dev/null
fi

openssl req -new -newkey rsa:3072 -nodes -sha256 -subj "/CN=$cn" \
    -keyout "$work/server.key" -out "$work/server.csr" 2>/dev/null
cat > "$work/ext.cnf" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=$san
EXT
openssl x509 -req -in "$work/server.csr" -CA "$out/ca.crt" -CAkey "$out/ca.key" \
    -CAcreateserial -CAserial "$work/ca.srl" -sha256 -days "$server_days" \
    -extfile "$work/ext.cnf" -out "$work/server.crt" 2>/dev/null
mv "$work/server.key" "$out/server.key"
mv "$work/server.crt" "$out/server.crt"
chmod 644 "$out/ca.crt" "$out/server.crt"
chmod 600 "$out/ca.key" "$out/server.key"
# Mosquitto 2.0 reads the key after dropping root for its own user: on the broker machine
# (a mosquitto group exists, we are root) the key is made readable by that group alone.
if [ "$(id -u)" = 0 ] && getent group mosquitto >/dev/null; then
    chgrp mosquitto "$out/server.key"
    chmod 640 "$out/server.key"
fi
echo "wrote $out/ca.crt, $out/ca.key, $out/server.crt ($san), $out/server.key"

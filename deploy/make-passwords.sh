#!/usr/bin/env bash
# The broker's password file for a list of homes and the hub's service user.
#
#   deploy/make-passwords.sh PASSWD_FILE SECRETS_FILE HOME [HOME ...]
#
# Convention (deploy/limbkin.acl): a home's MQTT username is its home id, the <home> level of
# limbkin/<home>/<wearer>/..., so HOME is a topic level: letters, digits, '_', '-', '.'. The hub
# connects as limbkin-hub, which is added to the list; no home may take that name.
#
# SECRETS_FILE holds the clear-text passwords, one "user:password" a line. A user already in it
# keeps its password; every other user gets a random one (openssl rand -base64 18), appended.
# The file is created mode 600: give each home its line, put the hub's password into the file
# hub.toml's password_file names, and keep the rest off shared disks.
#
# PASSWD_FILE (e.g. /etc/mosquitto/limbkin.passwd) is rewritten from scratch with mosquitto_passwd
# -b (salted PBKDF2-SHA512 hashes) for exactly these users: a home left off the list loses access.
# It is written mode 600, or 640 with group mosquitto where that group exists and we run as root
# (Mosquitto 2.0 reads it after dropping root for its own user). Reload the broker afterwards:
# systemctl reload mosquitto (SIGHUP re-reads the password and ACL files). Run it on the broker
# machine as root: mosquitto_passwd -b takes each password as an argument, which other local
# users could see in the process list while it runs.
set -euo pipefail

HUB_USER=${HUB_USER:-limbkin-hub}
MOSQUITTO_PASSWD=${MOSQUITTO_PASSWD:-$(command -v mosquitto_passwd || echo /usr/bin/mosquitto_passwd)}

if [ $# -lt 3 ]; then
    echo "usage: $0 PASSWD_FILE SECRETS_FILE HOME [HOME ...]" >&2
    exit 2
fi
passwd_file=$1
secrets=$2
shift 2
[ -x "$MOSQUITTO_PASSWD" ] || { echo "$0: mosquitto_passwd not found (apt-get install mosquitto)" >&2; exit 1; }
command -v openssl >/dev/null || { echo "$0: openssl not found (apt-get install openssl)" >&2; exit 1; }

users=()
for home in "$@"; do
    if [[ ! $home =~ ^[A-Za-z0-9_.-]+$ ]]; then
        echo "$0: home '$home': expected letters, digits, '_', '-' or '.' (an MQTT topic level)" >&2
        exit 2
    fi
    if [ "$home" = "$HUB_USER" ]; then
        echo "$0: '$HUB_USER' is the hub's user, not a home id" >&2
        exit 2
    fi
    users+=("$home")
done
users+=("$HUB_USER")

umask 077
[ -e "$secrets" ] || : > "$secrets"
chmod 600 "$secrets"

# the password of $1 in the secrets file (everything after the first ':'), empty if absent
lookup() {
    local line
    while IFS= read -r line || [ -n "$line" ]; do
        if [ "${line%%:*}" = "$1" ] && [ "$line" != "$1" ]; then
            printf '%s' "${line#*:}"
            return
        fi
    done < "$secrets"
}

tmp=$(mktemp "$(dirname "$passwd_file")/.limbkin.passwd.XXXXXX")
trap 'rm -f "$tmp"' EXIT
for user in "${users[@]}"; do
    password=$(lookup "$user")
    if [ -z "$password" ]; then
        password=$(openssl rand -base64 18)
        printf '%s:%s\n' "$user" "$password" >> "$secrets"
        echo "$user: new random password in $secrets"
    fi
    "$MOSQUITTO_PASSWD" -b "$tmp" "$user" "$password"
done
if [ "$(id -u)" = 0 ] && getent group mosquitto >/dev/null; then
    chgrp mosquitto "$tmp"
    chmod 640 "$tmp"
fi
mv "$tmp" "$passwd_file"
trap - EXIT
echo "wrote $passwd_file for ${#users[@]} users: ${users[*]}"

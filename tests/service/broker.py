"""The real Mosquitto broker for the service tests: started on a free port of 127.0.0.1
with a configuration written for the test (users, ACL, persistence, TLS), as Mosquitto's
own test suite starts it (the binary, then TCP-connect polls until it answers)."""
from __future__ import annotations

import shutil
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
PASSWD = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def have_mosquitto() -> bool:
    return Path(MOSQUITTO).exists()


@dataclass
class Broker:
    """A running broker: ``port``, ``users`` {name: password}; :meth:`stop` / :meth:`start`
    (same port, same persistence folder: a broker restart)."""

    folder: Path
    users: dict = field(default_factory=dict)
    acl: str | None = None
    persistence: bool = True
    tls: dict | None = None          # {"cafile", "certfile", "keyfile"}
    port: int = 0
    proc: subprocess.Popen | None = None

    def config(self) -> str:
        import os

        # started as root, mosquitto drops to the 'mosquitto' user, which cannot read the
        # test's private temporary folder: keep the test's own user
        lines = ([f"user {__import__('pwd').getpwuid(os.getuid()).pw_name}"] if os.getuid() == 0 else [])
        lines += [f"listener {self.port} 127.0.0.1",
                 f"persistence {'true' if self.persistence else 'false'}",
                 f"persistence_location {self.folder}/",
                 "autosave_interval 1",
                 "max_queued_messages 100000",
                 "log_dest stderr", "log_type error", "log_type warning"]
        if self.users:
            pw = self.folder / "passwd"
            pw.write_text("")
            for u, p in self.users.items():
                subprocess.run([PASSWD, "-b", str(pw), u, p], check=True, capture_output=True)
            lines += [f"password_file {pw}", "allow_anonymous false"]
        else:
            lines.append("allow_anonymous true")
        if self.acl is not None:
            (self.folder / "acl").write_text(self.acl)
            lines.append(f"acl_file {self.folder / 'acl'}")
        if self.tls:
            lines += [f"cafile {self.tls['cafile']}", f"certfile {self.tls['certfile']}",
                      f"keyfile {self.tls['keyfile']}"]
        return "\n".join(lines) + "\n"

    def start(self):
        if not self.port:
            self.port = free_port()
        conf = self.folder / "mosquitto.conf"
        conf.write_text(self.config())
        self.log = open(self.folder / "broker.log", "ab")
        self.proc = subprocess.Popen([MOSQUITTO, "-c", str(conf)], stdout=self.log, stderr=self.log)
        for _ in range(100):
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return self
            except OSError:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"mosquitto exited: {(self.folder / 'broker.log').read_text()}")
                time.sleep(0.05)
        raise RuntimeError("mosquitto did not start")

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(10)
        self.proc = None

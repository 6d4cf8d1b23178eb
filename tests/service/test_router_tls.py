"""``ddfg router`` on a TLS endpoint (a self-signed certificate made with openssl): a client
that trusts the certificate gets messages through; one that does not cannot connect."""

from __future__ import annotations

import shutil
import signal
import subprocess
import time

import pytest

from protocol.transport import TransportError, ZenohTransport
from tests.service.helpers import ddfg, free_port, kill_pid, port_free, wait_until

pytestmark = [pytest.mark.slow]


def make_cert(d) -> tuple[str, str]:
    cert, key = d / "cert.pem", d / "key.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-keyout",
            str(key),
            "-out",
            str(cert),
            "-subj",
            "/CN=localhost",
            "-addext",
            "subjectAltName=DNS:localhost,IP:127.0.0.1",
            "-addext",
            "basicConstraints=critical,CA:FALSE",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return str(cert), str(key)


@pytest.mark.timeout(120)
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_router_listens_on_tls_and_refuses_clients_without_the_certificate(tmp_path):
    cert, key = make_cert(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    router = ddfg(
        [
            "router",
            "--listen",
            ep,
            "--tls",
            f"listen_certificate={cert}",
            "--tls",
            f"listen_private_key={key}",
        ],
        tmp_path,
        "router",
    )
    clients = []
    try:
        assert wait_until(
            lambda: "listening on" in router.stdout or router.poll() is not None, 30
        ), router.output()
        trust = {"root_ca_certificate": cert}
        got: list[bytes] = []
        sub = ZenohTransport("client", connect=[ep], tls=trust, connect_deadline_s=10)
        clients.append(sub)
        sub.subscribe("ddfg/tls-test/x", lambda k, d: got.append(d))
        pub = ZenohTransport("client", connect=[ep], tls=trust, connect_deadline_s=10)
        clients.append(pub)
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            pub.put("ddfg/tls-test/x", b"over tls", block=True)
            time.sleep(0.2)
        assert got and got[0] == b"over tls"
        with pytest.raises(TransportError, match=str(port)):
            ZenohTransport(
                "client", connect=[ep], connect_deadline_s=1.0, retry_initial_s=0.2
            ).open().close()
    finally:
        for c in clients:
            c.close()
        kill_pid(router.pid, signal.SIGTERM)
        code = router.wait(timeout=20)
        router.kill()
    assert code == 0, router.output()
    assert port_free(port)

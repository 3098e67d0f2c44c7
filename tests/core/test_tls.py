"""TLS beyond loopback (issue 29): the group's own certificates, made by `isac up` with `cryptography`; plaintext
beyond loopback refused; a client without the certificate (or without the credential) gets no link at all;
logins carried to another host by `isac export` / `isac import`. Real Zenoh sessions on loopback."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading

import pytest
import zenoh

from isac_arch import credential as C
from isac_arch.bench.blackboard import free_port
from isac_arch.blackboard import open_session, zenoh_config
from isac_arch.config import load_config
from isac_arch.testing import patience, write_config

pytest.importorskip("cryptography")
from cryptography import x509  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID  # noqa: E402

CLI = [sys.executable, "-m", "isac_arch.cli.main"]


def _cfg(tmp_path, name="a", listen=None, **env):
    port = free_port()
    path = write_config(tmp_path / f"{name}.toml", data_dir=tmp_path / name, agents=["ltm"],
                        overrides={"zenoh.listen": listen or [f"tls/127.0.0.1:{port}"]})
    return load_config(path, environ={**os.environ, **env}), path


def test_plaintext_beyond_loopback_is_refused_in_one_line(tmp_path):
    _, path = _cfg(tmp_path, listen=["tcp/0.0.0.0:7972"])
    r = subprocess.run(CLI + ["up", "--config", str(path)], capture_output=True, text=True, timeout=60 * patience())
    assert r.returncode == 2 and "tcp/0.0.0.0:7972 reaches beyond this host in the clear" in r.stderr, r.stderr
    assert "use tls/0.0.0.0:7972" in r.stderr and "Traceback" not in r.stderr and len(r.stderr.splitlines()) <= 3
    # joining another host's router in the clear is refused too; on loopback, or over TLS, or meant, it is not
    cfg, _ = _cfg(tmp_path, "b")
    with pytest.raises(C.CredentialError, match="tcp/10.77.0.1:7971 reaches beyond"):
        C.check_exposure(cfg, ["tcp/10.77.0.1:7971"])
    C.check_exposure(cfg, ["tls/10.77.0.1:7971"])
    C.check_exposure(cfg, ["tcp/127.0.0.1:7971"])
    C.check_exposure(cfg.model_copy(update={"zenoh": cfg.zenoh.model_copy(update={"allow_insecure": True})}),
                     ["tcp/10.77.0.1:7971"])


def test_the_first_up_makes_the_groups_certificates_and_keeps_them(tmp_path):
    cfg, _ = _cfg(tmp_path, listen=["tls/0.0.0.0:7973", "tls/10.77.0.1:7973"])
    C.prepare(cfg, router=True)
    f = C.tls_files(cfg)
    for p in (f.ca, f.ca_key, f.router, f.router_key, f.host, f.host_key):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
        assert C.is_protected(p)
    ca = x509.load_pem_x509_certificate(f.ca.read_bytes())
    router = x509.load_pem_x509_certificate(f.router.read_bytes())
    host = x509.load_pem_x509_certificate(f.host.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for cert in (router, host):
        cert.verify_directly_issued_by(ca)  # raises if the CA did not sign it
    # the router's serves only, the host's connects only: the certificate other hosts hold cannot pass for a router
    assert list(router.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == \
        [ExtendedKeyUsageOID.SERVER_AUTH]
    assert list(host.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == \
        [ExtendedKeyUsageOID.CLIENT_AUTH]
    sans = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(i) for i in sans.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.77.0.1"}
    # a second `isac up` keeps the CA and the host certificate every other host holds
    before = (f.ca.read_bytes(), f.host.read_bytes())
    C.prepare(cfg, router=True)
    assert (f.ca.read_bytes(), f.host.read_bytes()) == before


def _client(cfg, endpoint, *, user=C.GROUP_USER, password=None, tls=True, certificate=True):
    cred = C.load_credential(cfg)
    zc = cfg.zenoh.model_copy(update={"mode": "connect", "connect": [endpoint]})
    settings = {"transport/auth/usrpwd": {"user": user, "password": password or cred.password(user)}}
    if tls:
        t = C.tls_settings(cfg, listening=False)
        if not certificate:
            t = {k: v for k, v in t.items() if not k.startswith("connect_") and k != "enable_mtls"}
        settings["transport/link/tls"] = t
    c = zenoh_config(zc, role="client", connect=[endpoint], settings=settings)
    # a refusal is what is awaited (a refused link is retried until this): not a bound on the success's time
    c.insert_json5("connect/timeout_ms", json.dumps(2000))
    return zenoh.open(c)


def test_a_client_without_the_certificate_or_the_credential_gets_no_link(tmp_path):
    cfg, _ = _cfg(tmp_path)
    cfg = C.prepare(cfg, router=True)
    ep = cfg.zenoh.listen[0]
    router = open_session(cfg, role="router")
    try:
        got, heard = [], threading.Event()

        def on(s):
            got.append(s.payload.to_bytes())
            heard.set()

        sub = router.declare_subscriber("isac/isac/**", on)
        with _client(cfg, ep) as ok:  # the certificate and the group's password: the message arrives
            ok.put("isac/isac/event/x", b"through")
            assert heard.wait(20 * patience()) and got == [b"through"]
        with pytest.raises(zenoh.ZError):
            _client(cfg, ep, certificate=False)  # the router asks for the group's certificate (mutual TLS)
        with pytest.raises(zenoh.ZError):
            _client(cfg, ep, password="not-the-password")  # the certificate alone is not enough
        with pytest.raises(zenoh.ZError):
            _client(cfg, "tcp/" + ep.partition("/")[2], tls=False)  # no plaintext on a TLS port
        sub.undeclare()
        assert got == [b"through"]
    finally:
        router.close()


def test_logins_carried_to_another_host(tmp_path):
    cfg, path = _cfg(tmp_path)
    C.prepare(cfg, router=True)
    cred = C.load_credential(cfg)
    out = {}
    for login in ("group", "operator", "observer"):
        other, other_path = _cfg(tmp_path, f"host-{login}")
        if login == "observer":  # the verbs, once: a file of mode 0600, then put in place on the other host
            r = subprocess.run(CLI + ["export", str(tmp_path / "o.login"), "--login", login, "--config", str(path)],
                               capture_output=True, text=True, timeout=60 * patience())
            assert r.returncode == 0 and stat.S_IMODE((tmp_path / "o.login").stat().st_mode) == 0o600, r.stderr
            r = subprocess.run(CLI + ["import", str(tmp_path / "o.login"), "--config", str(other_path)],
                               capture_output=True, text=True, timeout=60 * patience())
            assert r.returncode == 0 and "credential.json, tls-ca.pem, tls-host.pem, tls-host.key" in r.stdout, \
                r.stderr
            # a second import keeps what is there unless told to replace it
            r = subprocess.run(CLI + ["import", str(tmp_path / "o.login"), "--config", str(other_path)],
                               capture_output=True, text=True, timeout=60 * patience())
            assert r.returncode == 2 and "--replace" in r.stderr and "Traceback" not in r.stderr, r.stderr
        else:
            C.import_login(other, C.export_login(cfg, login))
        out[login] = C.load_credential(other)
        f = C.tls_files(other)
        assert f.host.read_bytes() == C.tls_files(cfg).host.read_bytes() and not f.ca_key.exists()
    assert out["group"] == cred
    assert out["operator"].password(C.CLI_USER) == cred.password(C.CLI_USER)
    assert out["observer"].password(C.OBSERVER_USER) == cred.password(C.OBSERVER_USER)
    # each login's file holds its own password and no secret: the observer cannot be the operator or the group
    for user in (C.CLI_USER, C.GROUP_USER, C.agent_user("actuator")):
        with pytest.raises(C.CredentialError, match="observer's login only"):
            out["observer"].password(user)
    with pytest.raises(C.CredentialError, match="not the group's credential"):
        C.prepare(load_config(tmp_path / "host-observer.toml"), router=True, connect=["tls/127.0.0.1:1"])
    with pytest.raises(C.CredentialError, match="no login 'root': expected one of group, operator, observer"):
        C.export_login(cfg, "root")

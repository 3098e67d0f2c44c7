"""Zenoh user/password authentication, configured through isac's config, with a real router."""


import pytest
import zenoh

from isac_arch.bench.blackboard import free_port
from isac_arch.blackboard import zenoh_config
from isac_arch.config import ZenohConfig


def test_wrong_password_is_refused(tmp_path):
    (tmp_path / "users.txt").write_text("isac:s3cret\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    router_cfg = ZenohConfig(listen=[ep], auth={"enabled": True, "user": "isac", "password": "s3cret",
                                                "dictionary_file": str(tmp_path / "users.txt")})
    router = zenoh.open(zenoh_config(router_cfg, role="router"))
    try:
        good = zenoh.open(zenoh_config(ZenohConfig(listen=[ep], auth={"enabled": True, "user": "isac",
                                                                      "password": "s3cret"}), role="client"))
        got = []
        sub = good.declare_subscriber("t/x", lambda s: got.append(s.payload.to_bytes()))
        good.put("t/x", b"1")
        import time
        time.sleep(0.3)
        assert got == [b"1"]
        sub.undeclare()
        good.close()
        bad_cfg = zenoh_config(ZenohConfig(listen=[ep], auth={"enabled": True, "user": "isac",
                                                              "password": "wrong"}), role="client")
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(bad_cfg)
    finally:
        router.close()

"""``weldseam router`` is closed by default: loopback unless told otherwise, loud when exposed."""

from __future__ import annotations

from graph_support import free_port, start_router, weldseam_graph


def test_router_without_listen_serves_loopback_only():
    from weldseam.graph.router import router_config

    _, endpoints = router_config(None, None)
    assert endpoints == ["tcp/127.0.0.1:7447"]


def test_router_on_a_network_address_without_tls_or_acl_warns_loudly():
    # 192.0.2.1 (TEST-NET-1) is no address of this host: the warning comes first, then the bind fails,
    # so nothing is ever served beyond loopback by this test
    r = weldseam_graph("router", "--listen", "tcp/192.0.2.1:7447", "--duration", "1")
    try:
        rc = r.wait()
    finally:
        r.kill()
    warnings = [line for line in r.err if line.startswith("WARNING")]
    assert len(warnings) == 1
    assert "tcp/192.0.2.1:7447" in warnings[0] and "TLS" in warnings[0] and "access control" in warnings[0]
    assert rc == 2 and r.err[-1].startswith("error:")


def test_router_on_loopback_says_nothing_alarming():
    r = start_router(free_port())
    try:
        r.proc.terminate()
        r.proc.wait(timeout=30)
    finally:
        r.kill()
    assert not [line for line in r.err if "WARNING" in line]
    assert "127.0.0.1" in "\n".join(r.out)

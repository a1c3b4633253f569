"""dvsa_container's requests and its component registry (no ROS needed)."""
from __future__ import annotations

import pytest

from dvsa_bringup.container import ComponentError, LoadRequest, component, components, parse_request
from dvsa_bringup.runner import composed_nodes


def test_every_node_of_the_graph_is_a_registered_component() -> None:
    assert {"plant", "clutch_manager", "controller", "recorder", "identifier"} <= set(components())
    assert component("plant").__name__ == "PlantNode"


def test_unknown_component_is_refused_with_the_registered_ones() -> None:
    with pytest.raises(ComponentError, match=r"unknown component 'plnat'.*clutch_manager.*plant"):
        component("plnat")


def test_requests_round_trip_and_malformed_ones_say_what_is_valid() -> None:
    req = LoadRequest("lqr_controller", "controller", ("--ros-args", "-p", "kind:=lqr"))
    assert parse_request(req.line()) == req
    assert parse_request('{"unload": "plant"}') == "plant"
    with pytest.raises(ComponentError, match="not JSON"):
        parse_request("load plant")
    with pytest.raises(ComponentError, match='"load": NAME, "component": COMPONENT'):
        parse_request('{"load": "plant"}')


def test_compose_options() -> None:
    assert composed_nodes(None) == ()
    nodes = composed_nodes("nodes")
    assert {"plant", "clutch_manager", "lqr_controller", "mpc_controller"} <= set(nodes) and "recorder" not in nodes
    assert "recorder" in composed_nodes("all")
    with pytest.raises(ValueError, match="'nodes' or 'all'"):
        composed_nodes("some")

"""The parameter-struct helper (sinus_common.params), without rclpy: what a mapping is
turned into, and the one-line errors for what it must refuse."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from sinus_common import params
from sinus_common.params import ParameterError, param


@dataclass(frozen=True)
class Example:
    rate_hz: float = param(500.0, "Step rate [Hz].", low=1.0, high=1000.0)
    steps: int = param(3, "Substeps.", low=1, high=10)
    name: str = param("flc", "A law.")
    enabled: bool = param(True, "On or off.")
    gains: tuple[float, ...] = param((1.0, 2.0), "Gains [1/s].", low=0.0, high=10.0)

    def validate(self) -> None:
        if len(self.gains) != 2:
            raise ValueError(f"gains: expected 2 values, got {len(self.gains)}")


def test_defaults_and_names_in_declaration_order() -> None:
    assert params.from_mapping(Example) == Example()
    assert params.names(Example) == ("rate_hz", "steps", "name", "enabled", "gains")
    infos = {name: info for name, _, info in params.fields(Example)}
    assert (infos["rate_hz"].low, infos["rate_hz"].high) == (1.0, 1000.0)
    assert infos["name"].read_only is True and infos["name"].low is None


def test_values_are_taken_as_the_fields_kinds() -> None:
    built = params.from_mapping(Example, {"rate_hz": 200, "gains": [3, 4.5], "enabled": False})
    assert built.rate_hz == 200.0 and isinstance(built.rate_hz, float)  # an int for a float
    assert built.gains == (3.0, 4.5) and isinstance(built.gains, tuple)  # a list for a tuple
    assert built.enabled is False
    assert params.to_mapping(built) == {
        "rate_hz": 200.0,
        "steps": 3,
        "name": "flc",
        "enabled": False,
        "gains": [3.0, 4.5],  # as a parameters file holds it
    }


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"rate": 1.0}, "plant: no parameter rate (its parameters: rate_hz, steps,"),
        ({"rate_hz": 0.5}, "plant: rate_hz: 0.5 out of range (expected 1 .. 1000)"),
        ({"steps": 2.0}, "plant: steps: expected an int, got 2.0"),
        ({"steps": True}, "plant: steps: expected an int, got True"),
        ({"enabled": 1}, "plant: enabled: expected a bool, got 1"),
        ({"name": 3}, "plant: name: expected a string, got 3"),
        ({"gains": 1.0}, "plant: gains: expected an array, got 1.0"),
        ({"gains": [1.0, 11.0]}, "plant: gains: (1.0, 11.0) out of range (expected 0 .. 10)"),
        ({"gains": [1.0, 2.0, 3.0]}, "plant: gains: expected 2 values, got 3"),  # validate()
    ],
)
def test_what_is_refused_is_one_line_naming_the_source_and_parameter(
    values: dict[str, object], message: str
) -> None:
    with pytest.raises(ParameterError) as info:
        params.from_mapping(Example, values, source="plant")
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_a_field_is_declared_rightly_or_not_at_all() -> None:
    with pytest.raises(TypeError, match="both low and high"):
        param(1.0, "half a range", low=0.0)
    with pytest.raises(TypeError, match="a range needs a number"):
        param("x", "a string with a range", low=0.0, high=1.0)
    with pytest.raises(TypeError, match="tuples"):
        param([1.0], "a list default")


def test_the_node_wide_structs_keep_the_nodes_values() -> None:
    timing = params.SenderTimingConfig(intruder_adopt_after_s=0.25, intruder_clear_after_s=0.5)
    assert (timing.adopt_after_ns, timing.clear_after_ns) == (250_000_000, 500_000_000)
    assert params.GraphNodeConfig() == params.GraphNodeConfig(stats_dir="", stop_flush_s=1.5)

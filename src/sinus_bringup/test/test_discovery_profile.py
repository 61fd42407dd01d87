"""The Fast DDS discovery profile env.sh installs: nodes started from the workspace's
environment announce themselves often enough to be matched (and an intruder named)
within a fraction of a second (docs/architecture.md, "Discovery")."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _seconds(element: ET.Element | None) -> float:
    assert element is not None
    sec = element.find("f:sec", NS)
    nanosec = element.find("f:nanosec", NS)
    return float(sec.text if sec is not None and sec.text else 0) + 1e-9 * float(
        nanosec.text if nanosec is not None and nanosec.text else 0
    )


def _profile() -> Path:
    return Path(get_package_share_directory("sinus_bringup")) / "config" / "fastdds_discovery.xml"


def test_the_installed_profile_is_a_default_participant_profile_announcing_often() -> None:
    root = ET.parse(_profile()).getroot()
    (participant,) = root.findall("f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    config = participant.find("f:rtps/f:builtin/f:discovery_config", NS)
    assert config is not None
    announce = _seconds(config.find("f:leaseAnnouncement", NS))
    lease = _seconds(config.find("f:leaseDuration", NS))
    assert 0.0 < announce <= 0.25
    assert lease >= 10 * announce  # many announcements may be lost before a node is dropped
    initial = config.find("f:initialAnnouncements", NS)
    assert initial is not None
    count = initial.find("f:count", NS)
    assert count is not None and int(count.text or 0) >= 5


@pytest.mark.skipif(
    "SINUS_WS" not in os.environ, reason="not run through env.sh (make test sets it)"
)
def test_env_sh_points_fast_dds_at_the_installed_profile() -> None:
    chosen = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or os.environ.get(
        "FASTDDS_DEFAULT_PROFILES_FILE"
    )
    assert chosen, "env.sh did not set FASTRTPS_DEFAULT_PROFILES_FILE"
    assert Path(chosen).is_file(), f"the discovery profile {chosen} does not exist"
    if Path(chosen).resolve() != _profile().resolve():
        pytest.skip(f"the caller chose a Fast DDS profile of their own: {chosen}")

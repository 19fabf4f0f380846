"""Settings from RHINO_* variables: defaults, parsing, one clear line for a bad value."""

import subprocess
import sys
from typing import ClassVar

import pytest

from shared.config import ConfigError, Settings


def test_defaults_and_parsing():
    s = Settings.from_env({"RHINO_CLOCK_SCALE": "2.5", "RHINO_SEED": "7", "RHINO_SIDE": "onboard",
                           "RHINO_ONBOARD_REDIS": "redis://127.0.0.1:1234/1"})
    assert s.clock_scale == 2.5 and s.seed == 7
    assert s.redis_url == "redis://127.0.0.1:1234/1"
    assert Settings.from_env({}).museum == "bonn"


@pytest.mark.parametrize("var,value,expect", [
    ("RHINO_CLOCK_SCALE", "fast", "RHINO_CLOCK_SCALE: expected a valid number"),
    ("RHINO_CLOCK_SCALE", "0", "RHINO_CLOCK_SCALE: expected greater than 0"),
    ("RHINO_ONBOARD_REDIS", "localhost:6379", "RHINO_ONBOARD_REDIS: expected a URL like redis://"),
    ("RHINO_LOG_LEVEL", "LOUD", "RHINO_LOG_LEVEL: expected 'DEBUG'"),
    ("RHINO_SEED", "-3", "RHINO_SEED: expected greater than or equal to 0"),
])
def test_bad_values_name_the_variable(var, value, expect):
    with pytest.raises(ConfigError) as e:
        Settings.from_env({var: value})
    assert str(e.value).startswith(expect)
    assert repr(value) in str(e.value) and "\n" not in str(e.value)


def test_service_prefix_for_own_fields():
    class LocalizeSettings(Settings):
        env_prefix: ClassVar[str] = "RHINO_LOCALIZE_"
        filter: str = "distance"
        beams: list[int] = [1]

    s = LocalizeSettings.from_env({"RHINO_LOCALIZE_FILTER": "entropy", "RHINO_MUSEUM": "carnegie",
                                   "RHINO_LOCALIZE_BEAMS": "[1, 2]"})
    assert s.filter == "entropy" and s.museum == "carnegie" and s.beams == [1, 2]
    with pytest.raises(ConfigError, match="RHINO_LOCALIZE_BEAMS: expected JSON"):
        LocalizeSettings.from_env({"RHINO_LOCALIZE_BEAMS": "[1, 2"})


def test_process_stops_with_one_line():
    code = "from shared.service import load_settings_or_exit; from shared.config import Settings; " \
           "load_settings_or_exit(Settings)"
    r = subprocess.run([sys.executable, "-c", code], env={"RHINO_CLOCK_SCALE": "-1", "PATH": ""},
                       capture_output=True, text=True, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines == ["rhino: invalid setting: RHINO_CLOCK_SCALE: expected greater than 0, got '-1'"]

"""SettingsMixin: the shared machinery of the methods' settings objects."""

import dataclasses
import numbers
from typing import ClassVar

import pytest
from sklearn.utils._param_validation import Interval, StrOptions

from sklift.triangulation import DLTSettings, OrthogonalSettings
from sklift.utils._settings import SettingsMixin


@dataclasses.dataclass(frozen=True)
class Smoothing(SettingsMixin):
    span: float = 5.0
    method: str = "ewma"
    max_gap: int | None = None

    _method: ClassVar[str] = "the smoothing"
    _parameter_constraints: ClassVar[dict] = {
        "span": [Interval(numbers.Real, 1, None, closed="left")],
        "method": [StrOptions({"ewma", "linear"})],
        "max_gap": [Interval(numbers.Integral, 1, None, closed="left"), None],
    }


def test_settings_are_checked_when_made_naming_the_class():
    assert Smoothing().as_params() == {"span": 5.0, "method": "ewma", "max_gap": None}
    with pytest.raises(ValueError, match=r"'span' parameter of Smoothing must be a float"):
        Smoothing(span=0.5)
    with pytest.raises(ValueError, match=r"'method' parameter of Smoothing must be a str among"):
        Smoothing(method="spline")


def test_settings_replace_is_a_checked_copy():
    settings = Smoothing(span=9.0)
    changed = settings.replace(max_gap=4)
    assert changed == Smoothing(span=9.0, max_gap=4)
    assert settings.max_gap is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.span = 3.0
    with pytest.raises(ValueError, match=r"'max_gap' parameter of Smoothing.replace"):
        settings.replace(max_gap=0)


def test_settings_check_puts_params_over_base():
    base = Smoothing(span=9.0)
    assert Smoothing.check({"method": "linear"}, base=base, caller="smooth") == Smoothing(
        span=9.0, method="linear"
    )
    assert Smoothing.check({}, caller="smooth") == Smoothing()
    with pytest.raises(ValueError, match=r"'span' parameter of smooth must be"):
        Smoothing.check({"span": -1.0}, base=base, caller="smooth")


def test_settings_unknown_name_is_a_type_error_listing_the_settings():
    with pytest.raises(TypeError) as info:
        Smoothing.check({"spam": 2.0, "zzz": 1}, caller="smooth")
    message = str(info.value)
    assert message.startswith("smooth got unexpected keyword argument(s) ['spam', 'zzz']")
    assert "'spam': did you mean 'span'?" in message
    assert message.count("did you mean") == 1  # nothing is close to 'zzz'
    assert message.endswith("the settings of the smoothing are ['span', 'method', 'max_gap'].")


def test_settings_from_params_takes_only_the_settings():
    params = {"span": 7.0, "method": "linear", "max_gap": 2, "n_jobs": 4}
    assert Smoothing.from_params(params) == Smoothing(7.0, "linear", 2)
    with pytest.raises(ValueError, match="'span' parameter of Smoothing"):
        Smoothing.from_params({**params, "span": 0})


@pytest.mark.parametrize("cls", [DLTSettings, OrthogonalSettings])
def test_the_methods_settings_share_the_mixin(cls):
    assert issubclass(cls, SettingsMixin)
    assert set(cls._parameter_constraints) == set(cls.names())
    assert cls.check({}, caller="f") == cls()
    with pytest.raises(TypeError, match=r"f got unexpected keyword argument\(s\) \['bogus'\]"):
        cls.check({"bogus": 1}, caller="f")

"""What every settings object of a method has: checked values, ``replace``, ``as_params``.

A method whose settings an estimator, its function twin and a file share keeps them in one
frozen dataclass with :class:`SettingsMixin` as a base (``OrthogonalSettings``,
``DLTSettings``): the dataclass's fields are the settings and their defaults, its
``_parameter_constraints`` (scikit-learn's) what each may be, and the estimator takes its
constraints from there, so that a setting is spelled once.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, ClassVar, TypeVar

from sklearn.utils._param_validation import validate_parameter_constraints

__all__ = ["SettingsMixin"]

S = TypeVar("S", bound="SettingsMixin")


class SettingsMixin:
    """Checked values, ``replace``, ``as_params`` and ``check`` for a frozen settings dataclass.

    A subclass is a ``@dataclasses.dataclass(frozen=True)`` whose fields are the settings; it
    sets ``_parameter_constraints`` (a constraint list per field, as an estimator's) and
    ``_method`` (what the settings are of, for the error messages: ``"the DLT"``).  Every new
    object is checked against the constraints, with the class (or ``replace``) named in the
    error.

    Examples
    --------
    >>> import dataclasses, numbers
    >>> from sklearn.utils._param_validation import Interval
    >>> from sklift.utils._settings import SettingsMixin
    >>> @dataclasses.dataclass(frozen=True)
    ... class Smoothing(SettingsMixin):
    ...     span: float = 5.0
    ...     _parameter_constraints = {"span": [Interval(numbers.Real, 1, None, closed="left")]}
    ...     _method = "the smoothing"
    >>> Smoothing().replace(span=9.0).as_params()
    {'span': 9.0}
    """

    _parameter_constraints: ClassVar[dict[str, list[Any]]]
    _method: ClassVar[str]

    def __post_init__(self) -> None:
        validate_parameter_constraints(
            self._parameter_constraints, self.as_params(), caller_name=type(self).__name__
        )

    def replace(self: S, **changes: Any) -> S:
        """A copy with ``changes``, checked as :meth:`check` does.

        Parameters
        ----------
        **changes
            New values of settings, by name.

        Returns
        -------
        settings : same type as this object
            A new object; this one is left as it is.
        """
        return self.check(changes, base=self, caller=f"{type(self).__name__}.replace")

    def as_params(self) -> dict[str, Any]:
        """The settings as a dict ``{name: value}`` (the values themselves, not copies).

        Returns
        -------
        params : dict
            Every setting under its parameter name, as the estimator's ``get_params`` has it.
        """
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    @classmethod
    def names(cls) -> list[str]:
        """The settings' names, in the order of the fields.

        Returns
        -------
        names : list of str
            The parameter names.
        """
        return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]

    @classmethod
    def from_params(cls: type[S], params: dict[str, Any]) -> S:
        """The settings among ``params`` (an estimator's ``get_params``), the others left out.

        Parameters
        ----------
        params : dict
            Parameters by name, with a value for every setting.

        Returns
        -------
        settings : this class
            Checked, with the class named in an error.
        """
        return cls(**{name: params[name] for name in cls.names()})

    @classmethod
    def check(cls: type[S], params: dict[str, Any], *, base: S | None = None, caller: str) -> S:
        """Settings from ``params`` (names and values) over ``base``, each checked.

        Parameters
        ----------
        params : dict
            Settings by name; an unknown name is a TypeError that lists the settings, as
            Python's own for an unknown keyword.
        base : settings of this class, default=None
            The settings ``params`` change (default the defaults).
        caller : str
            The function or class the user called, named in the error messages.

        Returns
        -------
        settings : this class
            ``base`` with ``params`` put in.

        Raises
        ------
        TypeError
            For a name that is not a setting.
        ValueError
            For a value that its constraints do not allow, with ``caller`` and the setting
            named (scikit-learn's ``InvalidParameterError``).
        """
        names = cls.names()
        unknown = sorted(set(params) - set(names))
        if unknown:
            close = {u: m[0] for u in unknown if (m := difflib.get_close_matches(u, names, n=1))}
            hint = "".join(f" ({u!r}: did you mean {m!r}?)" for u, m in close.items())
            raise TypeError(
                f"{caller} got unexpected keyword argument(s) {unknown}{hint}; the settings of "
                f"{cls._method} are {names}."
            )
        merged = {**(base or cls()).as_params(), **params}
        validate_parameter_constraints(cls._parameter_constraints, merged, caller_name=caller)
        return cls(**merged)

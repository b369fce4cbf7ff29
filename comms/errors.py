"""A value check's failure that names its field, so a caller can place it without reading the text.

`FieldError` is what a frozen dataclass's checks raise (``comms.loss.LinkSpec``, the scenario
specs in ``world.spec``): the field, the problem and the fix travel as attributes, and the
scenario loader joins the field to the key path of its one-line error
(``t3.toml: comms.pose.loss: a probability must be in [0, 1], got 2.0; ...``).
"""

from __future__ import annotations


class FieldError(ValueError):
    """``<Owner>.<key>: <problem>; <fix>`` (the owner, the key and the fix each when given).

    ``key`` is the field's name or a relative key path (``"size"``, ``"links[0].loss"``; ``""``
    for the table itself); ``owner`` the class whose check failed, when it is not the caller's own.
    """

    def __init__(self, key: str, problem: str, fix: str = "", owner: type | None = None) -> None:
        self.key = key
        self.problem = problem
        self.fix = fix
        self.owner = owner
        where = ".".join(p for p in (owner.__name__ if owner else "", key) if p)
        text = f"{where}: {problem}" if where else problem
        super().__init__(f"{text}; {fix}" if fix else text)

    def __reduce__(self) -> tuple[type, tuple[str, str, str, type | None]]:  # picklable
        return (type(self), (self.key, self.problem, self.fix, self.owner))

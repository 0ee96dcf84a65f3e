"""The exceptions of the guidance package."""


class ShapeError(ValueError):
    """An array did not have the shape a public function expects."""


class MissionError(ValueError):
    """A mission file is malformed; the message names the file and the key."""


class GraphError(ValueError):
    """A sensing graph is malformed (index out of range, self loop)."""


class FormationError(ValueError):
    """A desired formation is malformed (too few agents, coincident agents)."""


class RouteError(ValueError):
    """A direction or route is malformed (zero direction, repeated waypoint)."""


class GainDesignError(RuntimeError):
    """No stabilising gain could be designed; the message says which condition failed."""


def check_shape(name: str, array_shape: tuple[int, ...], expected: tuple[int | None, ...]) -> None:
    """Raise ShapeError unless ``array_shape`` matches ``expected`` (None matches any size)."""
    ok = len(array_shape) == len(expected) and all(
        e is None or e == s for s, e in zip(array_shape, expected, strict=True)
    )
    if not ok:
        shown = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ShapeError(f"{name}: expected shape {shown}, got {array_shape}")

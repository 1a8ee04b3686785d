"""Which method runs each frontend: the paper's or vtloc's improved one, chosen per frontend.

The paper's pipeline and vtloc's differ in two ways at once: the frontends that measure (gradient-descent
edge pose, Algorithm 1 POE, pyramid gradient-descent tactile alignment, against LM edges, derotated POE and
Gauss-Newton tactile alignment) and what is done with the measurements (a sequence, or one factor graph).
Choosing the frontends apart from the mode measures the two apart: every mode (vision, sequential,
fused) runs on the frontends chosen here.

Spelled on the command line as ``--frontends paper``, ``--frontends improved`` or per frontend,
``--frontends edges=paper,poe=improved`` (frontends not named keep ``improved``); ``both`` (the benches
and the demo) runs the two uniform choices side by side. An unknown name or key is refused naming it.
"""

from __future__ import annotations

from dataclasses import dataclass

METHODS = ("paper", "improved")
FRONTENDS = ("edges", "poe", "tactile")
BOTH = "both"


@dataclass(frozen=True)
class FrontendChoice:
    """The method of each frontend (``paper`` or ``improved``)."""

    edges: str = "improved"
    poe: str = "improved"
    tactile: str = "improved"

    def __post_init__(self):
        for key in FRONTENDS:
            value = getattr(self, key)
            if value not in METHODS:
                raise ValueError(f"{key}: frontend method must be one of {', '.join(METHODS)}, got {value!r}")

    @classmethod
    def uniform(cls, method: str) -> FrontendChoice:
        return cls(method, method, method)

    @property
    def name(self) -> str:
        """``paper`` or ``improved`` when every frontend agrees, else the per-frontend spelling."""
        methods = {getattr(self, k) for k in FRONTENDS}
        if len(methods) == 1:
            return methods.pop()
        return ",".join(f"{k}={getattr(self, k)}" for k in FRONTENDS)

    @property
    def any_paper(self) -> bool:
        return "paper" in (self.edges, self.poe, self.tactile)


def parse_frontends(text: str) -> FrontendChoice:
    """``paper``, ``improved`` or a comma list of ``frontend=method``; ValueError names what is wrong."""
    text = str(text).strip()
    if text in METHODS:
        return FrontendChoice.uniform(text)
    if not text:
        raise ValueError(f"expected {' or '.join(METHODS)} or a list such as edges=paper,poe=improved, got ''")
    choice: dict[str, str] = {}
    for part in text.split(","):
        key, sep, value = (s.strip() for s in part.partition("="))
        if not sep:
            raise ValueError(f"{part.strip()!r} is not a frontend method ({', '.join(METHODS)}) nor "
                             f"frontend=method (frontends: {', '.join(FRONTENDS)})")
        if key not in FRONTENDS:
            raise ValueError(f"unknown frontend {key!r} (known: {', '.join(FRONTENDS)})")
        if value not in METHODS:
            raise ValueError(f"{key}={value}: unknown frontend method {value!r} (known: {', '.join(METHODS)})")
        if key in choice:
            raise ValueError(f"frontend {key!r} is named twice in {text!r}")
        choice[key] = value
    return FrontendChoice(**choice)


def parse_frontend_sets(text: str, allow_both: bool = True) -> tuple[FrontendChoice, ...]:
    """``parse_frontends``, or with ``both`` the improved and the paper choices, in that order (the first
    drives a closed-loop session; the others watch the same records)."""
    if str(text).strip() == BOTH:
        if not allow_both:
            raise ValueError("'both' runs two pipelines; this command runs one: choose paper, improved or a list")
        return (FrontendChoice.uniform("improved"), FrontendChoice.uniform("paper"))
    return (parse_frontends(text),)


def frontends_type(allow_both: bool = True):
    """An argparse type for ``--frontends``: a tuple of choices; a bad one is a usage error naming it."""
    import argparse

    def frontends(text: str) -> tuple[FrontendChoice, ...]:
        try:
            return parse_frontend_sets(text, allow_both)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return frontends


FRONTENDS_HELP = ("frontend methods: paper, improved, or per frontend e.g. edges=paper,poe=improved "
                  "(frontends: edges, poe, tactile; unnamed ones improved)")

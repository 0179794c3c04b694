"""Exploration strategies of the grid: their names, the `steady-local` flags they stand for, labels.

A strategy name is what `--strategies` takes and what runs.csv stores:

=================  ================================================  ==========================
name               steady-local flags                                table label (as the paper)
=================  ================================================  ==========================
none               --exploration none                                w/o noise
gaussian           --exploration gaussian                            w/ unstructured
ou[-S]             --exploration ou -e sigma=S (S default 0.2)       w/ OU noise
param_noise[-S]    --exploration param_noise -e sigma=S (0.2)        w/ param noise
lowpass[-F]        --exploration lowpass [-e cutoff_hz=F]            w/ low-pass
gsde-N             --exploration gsde -e sample_freq=N               w/ gSDE-N
gsde-episodic      --exploration gsde -e sample_freq=-1              w/ gSDE-episodic
sde_obs-N          --exploration sde_obs -e sample_freq=N            w/ SDE(obs)-N
sde_obs-episodic   --exploration sde_obs -e sample_freq=-1           w/ SDE(obs)-episodic
=================  ================================================  ==========================

sigma=0.2 for OU and parameter noise is the paper's value ("Experiment setup"); it is passed
explicitly so that the runs do not depend on the launcher's defaults. A bare `gsde` / `sde_obs` /
`lowpass` passes no `-e` and takes the launcher's default.
"""

from __future__ import annotations

from dataclasses import dataclass

EXPLORATIONS = ("none", "gaussian", "ou", "param_noise", "lowpass", "gsde", "sde_obs")
"""Values of `steady-local --exploration`."""

PAPER_SIGMA = "0.2"
"""OU and parameter noise sigma of the paper's PyBullet comparison."""

_BASE_LABELS = {
    "none": "w/o noise",
    "gaussian": "w/ unstructured",
    "ou": "w/ OU noise",
    "param_noise": "w/ param noise",
    "lowpass": "w/ low-pass",
    "gsde": "w/ gSDE",
    "sde_obs": "w/ SDE(obs)",
}
_SUFFIX_PARAM = {"ou": "sigma", "param_noise": "sigma", "lowpass": "cutoff_hz"}
_SAMPLED = ("gsde", "sde_obs")


class StrategyError(ValueError):
    """A strategy name that the grid does not know; the message says which forms exist."""


@dataclass(frozen=True)
class Strategy:
    """One exploration strategy: `name` as given, the launcher's `exploration` and its `-e` params."""

    name: str
    exploration: str
    params: tuple[tuple[str, str], ...] = ()

    def launcher_flags(self) -> list[str]:
        """`--exploration NAME` plus one `-e KEY=VALUE` per parameter."""
        flags = ["--exploration", self.exploration]
        for key, value in self.params:
            flags += ["-e", f"{key}={value}"]
        return flags

    @property
    def label(self) -> str:
        return label(self.name)


def _number(text: str, name: str) -> str:
    try:
        float(text)
    except ValueError:
        raise StrategyError(f"strategy {name!r}: {text!r} is not a number") from None
    return text


def parse_strategy(name: str) -> Strategy:
    """The Strategy for a `--strategies` item; raise StrategyError for an unknown form."""
    text = name.strip()
    base, sep, suffix = text.partition("-")
    if base not in EXPLORATIONS:
        raise StrategyError(
            f"unknown strategy {text!r}: expected one of none, gaussian, ou[-SIGMA], param_noise[-SIGMA], "
            "lowpass[-CUTOFF_HZ], gsde[-N|-episodic], sde_obs[-N|-episodic]"
        )
    if base in ("none", "gaussian"):
        if sep:
            raise StrategyError(f"strategy {text!r}: {base} takes no parameter")
        return Strategy(text, base)
    if base in _SAMPLED:
        if not sep:
            return Strategy(text, base)
        if suffix == "episodic":
            return Strategy(text, base, (("sample_freq", "-1"),))
        if not suffix.isdigit() or int(suffix) < 1:
            raise StrategyError(f"strategy {text!r}: expected {base}-N with N >= 1, or {base}-episodic")
        return Strategy(text, base, (("sample_freq", str(int(suffix))),))
    key = _SUFFIX_PARAM[base]
    if sep:
        return Strategy(text, base, ((key, _number(suffix, text)),))
    if base in ("ou", "param_noise"):
        return Strategy(text, base, ((key, PAPER_SIGMA),))
    return Strategy(text, base)


def parse_strategies(text: str) -> list[Strategy]:
    """Comma-separated names, in the order given, without duplicates."""
    seen: dict[str, Strategy] = {}
    for item in text.split(","):
        if item.strip():
            strategy = parse_strategy(item)
            seen.setdefault(strategy.name, strategy)
    if not seen:
        raise StrategyError("no strategy given")
    return list(seen.values())


def label(name: str) -> str:
    """The paper's row label for a strategy name (the name itself when it is not a known form)."""
    base, sep, suffix = name.partition("-")
    if base not in _BASE_LABELS:
        return name
    if base in ("none", "gaussian") or not sep:
        return _BASE_LABELS[base]
    if base in _SAMPLED:
        return f"{_BASE_LABELS[base]}-{suffix}"
    unit = " Hz" if base == "lowpass" else ""
    param = "cutoff" if base == "lowpass" else "sigma"
    return f"{_BASE_LABELS[base]} ({param} {suffix}{unit})"


def sort_key(name: str) -> tuple[int, float, str]:
    """The paper's row order: no noise, unstructured, OU, param noise, (low-pass), then the SDE rows
    by sampling interval, episodic last; names of no known form go last, alphabetically."""
    base, _, suffix = name.partition("-")
    if base not in EXPLORATIONS:
        return (len(EXPLORATIONS), 0.0, name)
    rank = EXPLORATIONS.index(base)
    if base in _SAMPLED:
        interval = float("inf") if suffix == "episodic" else float(suffix) if suffix.isdigit() else -1.0
        return (rank, interval, name)
    return (rank, 0.0, name)


def is_sde(name: str) -> bool:
    """True for the gSDE / SDE rows (the paper puts them below a double rule)."""
    return name.partition("-")[0] in _SAMPLED

"""Design search, nonlinear stage: per-channel scores, eligibility and the choice (no ROS).

Every finalist and the passive TMD run on the scenario's disturbance and, when it has both,
on its floor disturbance alone and on its force disturbance alone (same realisations, same
plant draws). A score is the z1 RMS against the passive TMD on the same run,

    a = 20 log10(z1_rms / z1_rms_passive)   [dB; < 0 is better than the passive TMD],

summarised over the box (realisations × plant draws) by its 95th percentile or its worst.
The paper's promise (Section 2) is both channels at once: by default a design is eligible
only if neither channel is worse than the passive TMD, and the eligible design with the
lowest scenario score is chosen, unless it does not beat the shipped default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tmd_control.core.params import ParameterError

RANKS = ("scenario", "balanced", "floor", "force")  #: what the choice minimises
STATISTICS = ("p95", "worst")  #: how a (designs, samples) score is summarised over the box


def attenuation_db(z1_rms: np.ndarray, z1_passive: np.ndarray) -> np.ndarray:
    """a = 20 log10(z1_rms / z1_rms_passive) [dB], elementwise."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return 20 * np.log10(np.asarray(z1_rms, float) / np.asarray(z1_passive, float))


def summarise(att: np.ndarray, how: str) -> np.ndarray:
    """Per design (row): the 95th percentile or the worst (max) of its samples; +inf if any is not finite."""
    if how not in STATISTICS:
        raise ParameterError(f"tmd_tune.statistic = {how!r}: expected one of {list(STATISTICS)}")
    att = np.asarray(att, float)
    finite = np.all(np.isfinite(att), axis=1)
    safe = np.where(np.isfinite(att), att, 0.0)
    s = np.max(safe, axis=1) if how == "worst" else np.percentile(safe, 95, axis=1)
    return np.where(finite, s, np.inf)


@dataclass(frozen=True)
class Rule:
    """tmd_tune's eligibility and ranking: floor_min_db, force_min_db, rank, statistic.

    A channel's minimum attenuation m [dB] requires summary(a) <= -m (0: not worse than the
    passive TMD; 3: at least 3 dB better; -2: accepts up to 2 dB worse); None drops the rule.
    """

    floor_min_db: float | None = 0.0
    force_min_db: float | None = 0.0
    rank: str = "scenario"
    statistic: str = "p95"

    def __post_init__(self):
        if self.rank not in RANKS:
            hint = " (the statistic over the box is tmd_tune.statistic)" if self.rank in STATISTICS else ""
            raise ParameterError(f"tmd_tune.rank = {self.rank!r}: expected one of {list(RANKS)}{hint}")
        if self.statistic not in STATISTICS:
            raise ParameterError(f"tmd_tune.statistic = {self.statistic!r}: expected one of {list(STATISTICS)}")
        for name in ("floor_min_db", "force_min_db"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ParameterError(f"tmd_tune.{name} = {v!r}: expected a number of dB (0: not worse than "
                                     f"the passive TMD) or off")


@dataclass(frozen=True)
class ChannelScores:
    """(designs, samples) attenuations [dB] on the scenario and on each channel alone.

    A channel the scenario does not have is None; when the scenario has one channel only, that
    channel's scores are the scenario's.
    """

    scenario: np.ndarray
    floor: np.ndarray | None
    force: np.ndarray | None

    def summary(self, channel: str, how: str) -> np.ndarray | None:
        """summarise() of one channel ('scenario', 'floor' or 'force'), None if the scenario lacks it."""
        att = getattr(self, channel)
        return None if att is None else summarise(att, how)


def eligible(scores: ChannelScores, rule: Rule) -> np.ndarray:
    """Per design: every channel the scenario has meets its minimum attenuation."""
    ok = np.ones(len(scores.scenario), dtype=bool)
    for channel, minimum in (("floor", rule.floor_min_db), ("force", rule.force_min_db)):
        s = scores.summary(channel, rule.statistic)
        if s is not None and minimum is not None:
            ok &= s <= -float(minimum)
    return ok


def rank_score(scores: ChannelScores, rule: Rule) -> np.ndarray:
    """What the choice minimises, per design: the scenario's summary, one channel's, or
    (balanced) the worse of the two channels'."""
    if rule.rank == "balanced":
        parts = [s for s in (scores.summary("floor", rule.statistic), scores.summary("force", rule.statistic))
                 if s is not None]
        return np.maximum.reduce(parts)
    s = scores.summary(rule.rank, rule.statistic)
    if s is None:
        raise ParameterError(f"tmd_tune.rank = {rule.rank!r}: the scenario has no {rule.rank} disturbance; "
                             f"rank by scenario or by the channel it has")
    return s


@dataclass(frozen=True)
class Choice:
    """The chosen design's index (None: no design can be returned) and why."""

    index: int | None
    reason: str
    eligible: np.ndarray  #: per design, the channel rule holds (hard constraints aside)
    score: np.ndarray  #: per design, the rank score [dB]


def choose(scores: ChannelScores, feasible: np.ndarray, rule: Rule, default: int, names: list[str]) -> Choice:
    """The feasible, eligible design of lowest rank score if it beats ``default`` (the shipped
    design's index), else ``default`` (if it is feasible), with the reason in words."""
    score = rank_score(scores, rule)
    ok_el = eligible(scores, rule)
    ok = np.asarray(feasible, bool) & ok_el & np.isfinite(score)
    usable = bool(feasible[default]) and math.isfinite(score[default])
    what = f"{rule.rank} score ({rule.statistic} over the box)"
    if ok.any():
        best = int(np.argmin(np.where(ok, score, np.inf)))
        if best == default:
            return Choice(best, f"the shipped default is the best eligible design by its {what}", ok_el, score)
        if not usable or score[best] < score[default]:
            return Choice(best, f"the lowest {what} among the {int(ok.sum())} eligible design(s), "
                                f"{score[best] - score[default]:+.2f} dB against the shipped default", ok_el, score)
        why = (f"no eligible design beats the shipped default's {what} ({score[default]:+.2f} dB; best eligible "
               f"{names[best]} {score[best]:+.2f} dB)")
    else:
        why = "no design meets the channel rule (" + _rule_text(rule) + ") and every hard constraint"
    if usable:
        return Choice(default, why + "; the shipped default is kept", ok_el, score)
    return Choice(None, why + ", and the shipped default fails a hard constraint", ok_el, score)


def _rule_text(rule: Rule) -> str:
    def one(name, v):
        return f"{name} off" if v is None else f"{name} {v:g} dB"
    return f"{one('floor_min_db', rule.floor_min_db)}, {one('force_min_db', rule.force_min_db)}"


def rule_text(rule: Rule) -> str:
    """The rule in words, for the report."""
    return f"{_rule_text(rule)}, rank by {rule.rank}, {rule.statistic} over the box"

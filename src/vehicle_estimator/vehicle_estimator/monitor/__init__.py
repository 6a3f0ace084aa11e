"""Live monitoring of parameter convergence (see :mod:`.rules` for the verdict)."""
from .rules import NOT_EXCITED, SETTLED, SETTLING, RuleSettings, Verdict, judge, verdict_history

__all__ = ['RuleSettings', 'Verdict', 'judge', 'verdict_history', 'SETTLED', 'SETTLING', 'NOT_EXCITED']

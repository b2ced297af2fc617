"""The augmented-Lagrangian NLP solver: re-exports of :mod:`jaxgrasp.nlp`, where it lives."""

from jaxgrasp.nlp import Multipliers, NLPResult, Residuals, SolverConfig, StagewiseNLP, Status, solve_nlp

__all__ = ["Multipliers", "NLPResult", "Residuals", "SolverConfig", "StagewiseNLP", "Status", "solve_nlp"]

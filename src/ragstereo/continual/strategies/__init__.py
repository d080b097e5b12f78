"""Continual-learning strategies, one module each, registered by name.

Every strategy has the same small interface (see :class:`~ragstereo.continual.strategies.base.Strategy`):
learn a scene, predict a batch (with or without a scene hint), and its state to save and load.
"""

from ragstereo.continual.strategies.base import Strategy, StrategyContext
from ragstereo.continual.strategies.ewc import EWC
from ragstereo.continual.strategies.expert_gate import ExpertGate
from ragstereo.continual.strategies.finetune import Finetune
from ragstereo.continual.strategies.icarl import ICaRL
from ragstereo.continual.strategies.joint import Joint
from ragstereo.continual.strategies.learn_to_grow import LearnToGrow
from ragstereo.continual.strategies.moe import MoE
from ragstereo.continual.strategies.rag import RAG

STRATEGIES: dict[str, type[Strategy]] = {cls.name: cls for cls in (RAG, Finetune, EWC, ICaRL, ExpertGate, LearnToGrow,
                                                                   Joint, MoE)}


def get_strategy(name: str) -> type[Strategy]:
    try:
        return STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {sorted(STRATEGIES)}") from None

__all__ = ["STRATEGIES", "Strategy", "StrategyContext", "get_strategy", *(c.__name__ for c in STRATEGIES.values())]

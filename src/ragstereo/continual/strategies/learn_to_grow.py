"""Learn to Grow, as the RAG paper re-implements it: network-level growth with the same search
as RAG's growth (per layer: reuse a frozen unit of an earlier scene or add a new one, chosen by
the MdeNAS update and the parameter-aware score), but no task-specific cell search: every new
unit uses the base genotype. The original's "adapt" option (a small adapter on a reused layer)
and its DARTS relaxation are not part of this variant. Routing is RAG's: the Scene Router.
"""

from __future__ import annotations

from dataclasses import replace

from ragstereo.continual.strategies.rag import RAG


class LearnToGrow(RAG):
    name = "learn-to-grow"

    def __init__(self, context):
        preset = context.preset
        super().__init__(replace(context, preset=replace(preset, search=replace(preset.search, epochs=0))))

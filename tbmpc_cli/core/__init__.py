"""The core layer: the types every other layer shares and nothing above them.

Errors (:mod:`.errors`), the artifact frame (:mod:`.artifacts`), the pipeline
config's settings dataclasses (:mod:`.config`), the paper's values
(:mod:`.paper`), the linear model (:mod:`.model`), polytopes
(:mod:`.polytope`), the tube Z (:mod:`.tube`) and the tube design
(:mod:`.design`). Layers (docs/design.md §1): cli → stages → domain
(logs, ident, sets, controller, replay, sim, report) → core.
"""

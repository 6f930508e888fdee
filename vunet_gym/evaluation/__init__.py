"""Evaluation: image metrics, the paper's tables (:mod:`.tables`), and the closed-loop shield
evaluation (:mod:`.closed_loop`, with :mod:`.shield_metrics` and :mod:`.report`)."""

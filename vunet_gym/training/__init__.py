"""Training: the model-agnostic loops (:mod:`.loops`), the recipes that train and save each
shipped model (:mod:`.recipes`, ``vunet-gym train``) and shielded RL (:mod:`.rl`)."""

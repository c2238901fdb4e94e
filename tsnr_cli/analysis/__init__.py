"""Numbers from stored runs, no drawing: error signals and headline metrics (:mod:`.metrics`),
the paper's claims (:mod:`.claims`) and why a run failed them (:mod:`.diagnosis`).
Figures and tables draw what these return."""

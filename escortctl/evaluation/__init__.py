"""From samples to judgement: the samples a run is judged on (``samples``), the criteria
registry (``criteria``), the measures of (15)-(17), verdicts and twisted states (``measures``),
the one judged run (``judged``), and the predictions made before a run (``predict``; the
forecast of this start's run, ``forecast``, from its ``transient`` and its ``phase``
dynamics)."""

"""From samples to judgement: the measures of (15)-(17), criteria, verdicts, twisted states,
and the predictions made before a run."""

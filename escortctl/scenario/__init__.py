"""The input format: scenario bytes -> validated model -> compiled
:class:`~escortctl.problem.Problem`.

Every problem found on the way is an :class:`~escortctl.scenario.errors.Issue` that names its
``FILE:LINE:COL`` and field. The way in is :func:`escortctl.scenario.loader.load`.
"""

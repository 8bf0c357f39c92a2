"""escortctl: simulate and check multi-robot escorting and patrolling missions.

The method is Gao, Song & Li, "Cooperative Control of Multiple Nonholonomic Robots for Escorting
and Patrolling Mission Based on Vector Field", IEEE Access.
"""

__version__ = "0.1.0"

"""simxval's shared, domain-free building blocks (the packages ``plants``, ``controllers`` and ``harness`` hold
the domain code): :mod:`simxval.registry`, the generic name -> object registry. Imports nothing heavy."""

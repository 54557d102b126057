"""Invariant sets for Tube-Based MPC: polytopes, the ε-outer mRPI set Z
(Raković et al. 2005), tightened constraints, the terminal set (MOAS) and the
``sets.json`` design. Modules: :mod:`.polytope`, :mod:`.mrpi`, :mod:`.moas`,
:mod:`.design`."""

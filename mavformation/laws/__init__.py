"""The paper's control laws as pure, vectorised functions (no I/O, no state).

Angles follow ``shared/CONVENTIONS.md``: local x east, y north; ``heading`` is
the compass heading psi (clockwise from north); bearings between agents are
measured counter-clockwise from the velocity, as in eq. (12).
"""

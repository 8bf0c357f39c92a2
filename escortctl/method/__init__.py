"""The paper's blocks as pure numpy functions over ``(B, n, ...)`` arrays: no I/O, no globals.

graph (Assumption 1, Lemma 1), angles, hfunction (Assumption 2), controller (18)-(28),
estimator (4)-(5), differentiator (8), unicycle (the plant), network (lossy, delayed links).
"""

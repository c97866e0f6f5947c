"""The learning core of multinet-view: runs, modes, labels, data moments, networks, training.

It knows nothing of HTTP, Rerun or viser; `viewer` builds the application on top of it.
"""

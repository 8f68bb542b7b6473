"""Opt-in accelerators of the core: generated and compiled code, the stage-wise QP for HPIPM.

Each is a subclass or a drop-in of a core object, tested equal to the function it replaces
(book chapter ``book/10_sampling_time.ipynb``).
"""

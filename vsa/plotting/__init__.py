"""The book's figures: one module per chapter, one function per figure, each returning a matplotlib Figure.

Book chapter: ``book/08_reproduction.ipynb`` (the paper's figures); every chapter draws its figures from here.
:mod:`~vsa.plotting.paper` holds the paper's Figs. 3-4 and the rest of ``make figures``;
``chNN_<name>`` the figures of ``book/NN_<name>.ipynb``; :mod:`~vsa.plotting.style` the shared
styles, labels from the model's metadata and :func:`~vsa.plotting.style.save_figure`.
"""

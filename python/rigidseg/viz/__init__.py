"""Looking at a result: the HTML viewer (:mod:`~rigidseg.viz.view`, its page in ``web/``),
PNG/GIF renders (:mod:`~.render`) and plots (:mod:`~.plots`)."""

"""The steps msx adds beyond the paper's chain, each measured against it (docs/notes/results-record.md).

They read the original frame where the network's mask is not enough:

* :mod:`~magsuture.localize.rescue.end_trace`: follow the needle past the mask's ends while the bar
  across the line looks like the needle; the bevel at the tip; the thread cut at the tail.
* :mod:`~magsuture.localize.rescue.end_check`: distrust an end where the needle's contrast goes on
  or the image saturates.
* :mod:`~magsuture.localize.rescue.bar_search`: search for the needle's bar (or its thin specular
  line) near an expected pose where the mask holds too little.
* :mod:`~magsuture.localize.rescue.polarity`: which end is the tip, read from the ends' shape (EndNet).
* :mod:`~magsuture.localize.rescue.sampling`: bilinear colour samples at arbitrary points, which they share.

A frame the network finds nothing in is looked at again turned by 90 degrees
(``rotate_retry``, in :mod:`magsuture.localize.pipeline`).
"""

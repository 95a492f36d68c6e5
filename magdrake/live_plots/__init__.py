"""Live plots of a running simulation in the browser, beside the Meshcat view.

:class:`LivePlotServer` serves, on loopback, a static page (``static/index.html``) that draws the
run's signals with uPlot (vendored, ``static/vendor/uplot-1.6.32``) and polls ``/data`` for new
rows.  The rows come from a LeafSystem's periodic publish
(:class:`magdrake.systems.visualization.live_feed.LivePlotFeed`) that pushes them into the server's
:class:`PlotBuffer`: the server is an I/O sink, like a file; the run-time data of the simulation
stay in the Drake Context.  Drake-free (standard library only).
"""
from __future__ import annotations

from .buffer import PlotBuffer
from .server import LivePlotServer

__all__ = ["LivePlotServer", "PlotBuffer"]

"""The report of a run folder, from stored results only (the last step of the flow): :mod:`.scenario` (what is read
and how it is faceted), :mod:`.style` (palette, line styles, figure text; imports nothing of the harness),
:mod:`.figures` (the PNGs), :mod:`.interactive` (the Plotly view), :mod:`.tables` (the tables and provenance) and
:mod:`.render` (``write_report``: report.md and report.html). Nothing is imported here: importing the package stays
light."""

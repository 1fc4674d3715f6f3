"""The report of a run folder, from stored results only (the last step of the flow): :mod:`.scenario` (what is read
and how it is faceted), :mod:`.style` (palette, line styles, figure text; imports nothing of the harness),
:mod:`.figures` (the PNGs), :mod:`.sweep` (metrics against the swept parameters), :mod:`.interactive` with
:mod:`.plotly_layout` (the Plotly view), :mod:`.tables` and :mod:`.plant_changes` (the tables and provenance),
:mod:`.jobs` with :mod:`.worker` (figure stamps, so only what changed is redrawn, and a worker process) and
:mod:`.render` (``write_report``: report.md and report.html). Nothing is imported here: importing the package stays
light."""

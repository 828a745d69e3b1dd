"""Reproduction of both papers' tables and figures: one builder per item in
paper000.py and paper001.py, each ``build(out_dir, *, quick=False, progress=False) ->
Item``; report.py writes the Markdown + JSON report of published vs computed numbers."""

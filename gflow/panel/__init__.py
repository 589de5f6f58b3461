"""The live front panel: a diagram's loop run in real time in the background, shown and steered from a browser page.

`gflow panel DIAGRAM` serves the page (gflow.panel.server, Bokeh's server); the run, its
knobs and its log are a Session (gflow.panel.session); the `panel:` section of a diagram
declares the controls and scopes (gflow.panel.spec). Bokeh is an optional dependency:
`pip install 'gflow[panel]'`.
"""

"""HTML reports: one self-contained file of data, derivatives, models and their comparison.

`build_report` returns the HTML text and `write_report` writes it atomically. The page opens
offline in any browser: plotly.js is embedded once, figures are plotly JSON drawn by one small
script, and every string from a log or a model folder is escaped.
"""

from __future__ import annotations

from sysid.report.render import NOT_COMPUTED, build_report, expand_model_dirs, write_report

__all__ = ["NOT_COMPUTED", "build_report", "expand_model_dirs", "write_report"]

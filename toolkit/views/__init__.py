"""Views of the analysis: response data, their plots and the HTML report.

Computing and drawing stay apart: :mod:`toolkit.views.responses` returns data
(``*_response``), :mod:`toolkit.views.plots` draws it (``*_plot``, matplotlib), and
:mod:`toolkit.views.report` assembles a self-contained HTML report from both.
"""

"""The evaluation suite: the thesis's experiments (chapter 3) and success rates over many scenes.

``evaluate_affordance <experiment>`` runs one of single, novel, real, list, rates (or all) and
writes a report folder: report.md, results.json and PNG figures.
"""

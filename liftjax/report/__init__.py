"""`liftjax report RESULTS_DIR`: the paper's figures and a report.md / report.html from a sweep."""

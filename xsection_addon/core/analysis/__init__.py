"""Measuring clouds and sections: density and spacing, mesh evaluation, the densification
experiment, the HTML report and its charts."""

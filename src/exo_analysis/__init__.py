"""The paper report, the interpretation study, run series, plots and bag readers."""

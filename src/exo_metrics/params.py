"""Parameters of the metrics node."""
from exo_common.params import ParamSpec, period_spec

METRICS_PARAM_SPECS = (
    period_spec("sample period the indices integrate over, s"),
    ParamSpec("publish_period", "double", 0.1,
              "period of the running indices on /exo/metrics, s", low=0.0, low_open=True,
              high=60.0),
)

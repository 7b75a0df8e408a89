"""Where truth comes from. Every source yields the same columnar truth chunks (see ``record``)."""

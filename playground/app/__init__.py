"""The browser playground (viser): one session per tab, one solver worker for all of them."""

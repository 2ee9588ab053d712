"""sac-pid-toolkit: classical control analysis of legged-robot joint PID gains."""

__version__ = "0.1.0"

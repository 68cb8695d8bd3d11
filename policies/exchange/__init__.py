"""Pairwise exchange: a local search over which UAV flies which part of the day (not the paper)."""

from uav_twin.policies.exchange.search import ExchangeResult, exchange_schedule

__all__ = ["ExchangeResult", "exchange_schedule"]

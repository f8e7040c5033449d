"""Test tiers: every test module is in exactly one (markers registered in pyproject.toml).

- ``unit``: one process, no bus: the task, the contract, the C library, the sim's worlds, the stores,
  the arbiter's rules, the report's builder. ``make test-fast`` runs this tier (under a minute).
- ``integration``: one part over a real Zenoh router on loopback: a service alone, the gateway over a
  stand-in backbone, the supervisor, the conformance kit; or a model checked against another (the
  kinematic fit against fresh physics).
- ``e2e``: a whole stack (sim, arbiter and a learner or the gateway working together), a browser,
  or a lab network of namespaces.

``make test`` runs all three; ``ARGS="-m integration"`` picks one.
"""

from __future__ import annotations

import pytest

from support import browser as chromium

TIERS = {
    "unit": [
        "test_arbiter_core", "test_config", "test_contract", "test_experiment_fleet", "test_experiment_planner",
        "test_experiment_report", "test_experiment_stats", "test_gateway_memory", "test_layout", "test_learner_nfq",
        "test_nfq_patterns", "test_rprop", "test_schedule_confidence", "test_sim_dynamic", "test_sim_estimator", "test_sim_getup",
        "test_sim_halt", "test_sim_model", "test_sim_render", "test_sim_shove", "test_sim_shove_bound", "test_stores", "test_task",
        "test_uvicorn_pin",
    ],
    "integration": [
        "test_contract_page", "test_exits", "test_gateway_api", "test_gateway_hardening", "test_learner_health",
        "test_sim_kinematic_fit", "test_sim_service", "test_sim_service_dynamic", "test_supervisor",
    ],
    "e2e": [
        "test_arbiter_control", "test_arbiter_faults", "test_backbone_e2e", "test_backbone_faults", "test_datasets",
        "test_fleet", "test_fuzz", "test_gateway_browser", "test_gateway_e2e", "test_gateway_layout",
        "test_gateway_turns", "test_gateway_view", "test_lerobot_load", "test_multihost", "test_secure_bus",
        "test_zoo",
    ],
}
TIER_OF = {module: tier for tier, modules in TIERS.items() for module in modules}


def pytest_collection_modifyitems(config, items):
    untiered = sorted({item.path.stem for item in items if item.path.stem not in TIER_OF})
    if untiered:
        raise pytest.UsageError(f"{', '.join(untiered)}: no test tier; add each to TIERS in tests/conftest.py")
    for item in items:
        item.add_marker(TIER_OF[item.path.stem])


@pytest.fixture(scope="module")
def browser():
    """One headless chromium for a test module (each test opens its own context)."""
    with chromium.launch() as b:
        yield b

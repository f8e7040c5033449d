"""teleolearn: teach a robot by teleoperating it.

Import names: teleolearn.contract (key expressions and messages),
teleolearn.config (the typed configuration), teleolearn.task (features,
cost, S+), teleolearn.bus (Zenoh plumbing), and one subpackage per service:
teleolearn.sim, .arbiter, .learner, .gateway; teleolearn.rprop is the C
library's binding; teleolearn.deploy the router and supervisor.
"""

"""MkDocs hook: pages print facts from the live package, so they cannot drift.

``<!-- live:env-spaces -->`` in a page becomes the spaces and observation layout
of freshly built envs; ``<!-- live:scenarios -->`` the table of shipped scenarios.
"""

from __future__ import annotations

from typing import Any


def _env_spaces() -> str:
    from quadformation import formation_v0

    lines = [
        "| scenario | action_mode | agents | observation space | action space | state space |",
        "|---|---|---|---|---|---|",
    ]
    for scenario in ("paper", "hexagon_ring", "random_50"):
        for mode in ("acceleration", "thrust_torque"):
            env = formation_v0.parallel_env(scenario=scenario, action_mode=mode)
            a = env.possible_agents[0]
            lines.append(
                f"| {scenario} | {mode} | {len(env.possible_agents)} | "
                f"`{env.observation_space(a)}` | `{env.action_space(a)}` | `{env.state_space}` |"
            )
    env = formation_v0.parallel_env(scenario="paper")
    title = "Observation layout of `paper` (acceleration mode), from `env.obs_layout.parts()`:"
    lines += ["", title, "", "| part | slice |", "|---|---|"]
    for name, sl in env.obs_layout.parts().items():
        lines.append(f"| `{name}` | `[{sl.start}:{sl.stop}]` |")
    return "\n".join(lines)


def _scenarios() -> str:
    from quadformation import list_scenarios, load_scenario

    lines = ["| name | agents | topology | formation | description |", "|---|---|---|---|---|"]
    for name in list_scenarios():
        sc = load_scenario(name)
        lines.append(
            f"| `{name}` | {sc.n_agents} | {sc.topology.name} | {sc.formation_name} | "
            f"{sc.description} |"
        )
    return "\n".join(lines)


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    if "<!-- live:env-spaces -->" in markdown:
        markdown = markdown.replace("<!-- live:env-spaces -->", _env_spaces())
    if "<!-- live:scenarios -->" in markdown:
        markdown = markdown.replace("<!-- live:scenarios -->", _scenarios())
    return markdown

"""Write the campaign specs of the uncertainty study (docs/uncertainty-study.md) here.

    python examples/ua/make_specs.py

One spec per (method pair, scenario, position noise): every episode i of a cell draws its
perturbation and noise from SeedSequence([seed, i]), shared by the two methods of the pair.
"""

from pathlib import Path

HERE = Path(__file__).parent
NOISE = (0.0, 0.5, 1.0, 2.0)
ALL = ("paper", "head-on", "crossing", "overtaking", "converging", "swarm", "goal-behind")
PLAN = {
    # pair name: (methods, scenarios, noise levels, episodes)
    "avo-vo": (["avo", "avo-ua", "vo", "vo-ua"], ALL, NOISE, 100),
    "cbf": (["cbf", "cbf-cc"], ("paper", "head-on", "overtaking"), NOISE, 100),
    "mpc": (["mpc", "mpc-cc"], ("head-on",), (0.5, 1.0), 10),
}
TEMPLATE = """# uncertainty study cell (examples/ua/make_specs.py); units m, s, m/s, deg
[campaign]
seed = 20261215
episodes = {episodes}
methods = {methods}
scenario = "{scenario}"
confidence = 0.95

[noise]
position_sigma = {sigma}
accel_sigma = 0.001
init_velocity_sigma = 0.1

[perturb]
obstacle_position_sigma = 0.5
obstacle_heading_sigma_deg = 2.0
rover_heading_sigma_deg = 1.0
"""

if __name__ == "__main__":
    for pair, (methods, scenarios, noise, episodes) in PLAN.items():
        for scen in scenarios:
            for sigma in noise:
                path = HERE / f"{pair}-{scen}-noise{sigma:g}.toml"
                path.write_text(
                    TEMPLATE.format(
                        episodes=episodes,
                        methods="[" + ", ".join(f'"{m}"' for m in methods) + "]",
                        scenario=scen,
                        sigma=sigma,
                    )
                )
                print(path)

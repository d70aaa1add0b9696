#!/usr/bin/env python3
"""Read and set a parameter (MAVSDK 4, native asyncio API).

python examples/parameters.py --url udpin://0.0.0.0:14540 --name MIS_TAKEOFF_ALT --value 3.0
"""

import argparse
import asyncio

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.param import ParamAsync


async def main(url: str, name: str, value: float) -> None:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {url}")
        param = ParamAsync(system)
        everything = await param.get_all_params()
        print(f"{len(everything.float_params)} float and {len(everything.int_params)} int parameters")
        before = await param.get_param_float(name)
        print(f"{name} = {before:.6g}")
        await param.set_param_float(name, value)
        after = await param.get_param_float(name)
        print(f"{name} set to {after:.6g}")
        if abs(after - value) > 1e-6:
            raise SystemExit(f"{name} reads {after} after setting {value}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--name", default="MIS_TAKEOFF_ALT", help="a float parameter")
    parser.add_argument("--value", type=float, default=3.0, help="the value to set")
    args = parser.parse_args()
    asyncio.run(main(args.url, args.name, args.value))

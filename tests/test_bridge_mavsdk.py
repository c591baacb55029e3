"""The bridge against an independent MAVLink peer: an autopilot emulated with MAVSDK 4 server plugins.

docs/mavlink.md §3: this peer announces autopilot GENERIC (so the link falls back to PX4 encoding), answers
params and arming through MAVSDK's own server code, and hands us the setpoints it received as MAVSDK
decoded them - a second opinion on our framing, ids and type_mask.
"""

from __future__ import annotations

import asyncio
import json

import mavsdk
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action_server import ActionServerAsync
from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
from mavsdk.asyncio.plugins.param_server import ParamServerAsync

from mavformation.bridge import VehicleLink
from mavformation.state import Setpoint
from tests.bridge_peer import run

pytestmark = pytest.mark.integration


def test_link_against_a_mavsdk_server_autopilot() -> None:
    mavsdk.log_subscribe(lambda level, msg, file, line: True)

    async def main() -> None:
        link = VehicleLink("udpin://127.0.0.1:0")
        await link.open()
        assert link.local_address is not None
        config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        async with Mavsdk(config) as emulator:
            await emulator.add_any_connection(f"udpout://127.0.0.1:{link.local_address[1]}")
            component = await emulator.server_component()
            params = ParamServerAsync(component)
            await params.provide_param_float("MIS_TAKEOFF_ALT", 2.5)
            action = ActionServerAsync(component)
            await action.set_armable(True, True)

            async def arm_request() -> bool:
                # MAVSDK's action server only answers ARM_DISARM while someone subscribes
                async for _result, request in action.subscribe_arm_disarm():
                    return bool(request.arm)
                raise AssertionError("subscription ended")

            arm_seen = asyncio.create_task(arm_request())
            direct = MavlinkDirectServerAsync(component)

            assert await link.wait_discovered(10.0) == 1
            assert link.flavour is not None and link.flavour.name == "px4"  # GENERIC -> PX4 encoding
            assert (await link.get_param("MIS_TAKEOFF_ALT")).value == 2.5
            assert (await link.set_param("MIS_TAKEOFF_ALT", 4.0)).value == 4.0
            assert await params.retrieve_param_float("MIS_TAKEOFF_ALT") == 4.0
            await link.arm()  # COMMAND_ACK from MAVSDK's action server, then HEARTBEAT armed
            assert link.armed and await asyncio.wait_for(arm_seen, 5.0)

            async def first_setpoint() -> dict[str, float]:
                async for msg in direct.subscribe_message("SET_POSITION_TARGET_LOCAL_NED"):
                    assert (msg.system_id, msg.component_id, msg.target_system_id) == (245, 190, 1)
                    fields: dict[str, float] = json.loads(msg.fields_json)
                    return fields
                raise AssertionError("subscription ended")

            receiver = asyncio.create_task(first_setpoint())
            await asyncio.sleep(0.3)
            for _ in range(20):
                link.send_setpoint(Setpoint(1, [1, 2, -3], [0.5, 0, 0], [0, 0, 0]))
                await asyncio.sleep(0.05)
                if receiver.done():
                    break
            fields = await asyncio.wait_for(receiver, 5.0)
            assert fields["type_mask"] == 0x0C00 and fields["coordinate_frame"] == 1
            assert (fields["target_system"], fields["target_component"]) == (1, 1)
            assert (fields["x"], fields["y"], fields["z"], fields["vx"]) == (1.0, 2.0, -3.0, 0.5)
        await link.close()

    run(main())

# Copyright 2026 auv_fault_recovery contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Several vehicles in one campaign (issue #29 item 1): the grid once per vehicle entry."""

from auv_fault_recovery.campaign.grid import bundled_config_path, campaign_config_from_dict, \
    expand, load_campaign_config
import pytest

NAMES = ('surge_port', 'surge_starboard', 'heave_bow', 'heave_stern', 'sway')
STANDIN = 'auv_fault_recovery.campaign.standin:fly_method'


def two_vehicles(**changes) -> dict:
    """Return a stand-in campaign of the Girona 500 and the BlueROV2 Heavy as YAML data."""
    data = {'flight': STANDIN, 'faults': [{'type': 'dead'}, {'type': 'partial', 'value': 0.5}],
            'starts': ['rest'], 'goals': [[3.0, 0.0]], 'seeds': 1,
            'vehicles': [
                {'vehicle': 'girona500.yaml', 'thrusters': ['surge_port', 'sway']},
                {'vehicle': 'bluerov2_heavy.yaml', 'thrusters': ['h_rear_port'],
                 'faults': [{'type': 'dead', 'also': [{'thruster': 'v_rear_port',
                                                       'type': 'dead'}]}],
                 'goals': [[0.0, 2.0]]}]}
    data.update(changes)
    return data


def test_each_vehicle_flies_its_own_thrusters_faults_and_goals() -> None:
    config = campaign_config_from_dict(two_vehicles(), NAMES)
    assert config.vehicle_names == ('girona500', 'bluerov2_heavy')
    specs = expand(config, ('none', 'recovery'), NAMES)
    girona = [s for s in specs if s.vehicle_name == 'girona500']
    heavy = [s for s in specs if s.vehicle_name == 'bluerov2_heavy']
    # 2 faults x 2 thrusters x 2 methods, then 1 x 1 x 2; in the entries' order.
    assert (len(girona), len(heavy)) == (8, 2)
    assert specs[:8] == girona
    assert {s.thruster_name for s in girona} == {'surge_port', 'sway'}
    assert {s.thruster_name for s in heavy} == {'h_rear_port'}
    assert {s.goal for s in heavy} == {(0.0, 2.0)} and {s.goal for s in girona} == {(3.0, 0.0)}
    assert heavy[0].table_fields()['faults'] == 'h_rear_port dead + v_rear_port dead'
    # Every task names its vehicle file, and the ids are unique across the vehicles.
    assert all(s.to_task()['vehicle'].endswith(f'{s.vehicle_name}.yaml') for s in specs)
    assert len({s.scenario_id for s in specs}) == len(specs)


@pytest.mark.parametrize('change, message', [
    ({'vehicles': []}, 'non-empty list'),
    ({'vehicles': [{'thrusters': ['sway']}]}, r'vehicles\[0\]'),
    ({'vehicles': [{'vehicle': 'girona500.yaml', 'thrusters': ['sway'], 'seeds': 3}]},
     r'vehicles\[0\]'),
    ({'vehicles': [{'vehicle': 'bluerov2_heavy.yaml', 'thrusters': ['sway']}]},
     r'vehicles\[0\].*thruster'),
    ({'vehicles': [{'vehicle': 'girona500.yaml', 'thrusters': ['sway']}] * 2}, 'different'),
    ({'vehicle': 'girona500.yaml'}, 'either vehicle or vehicles'),
])
def test_a_bad_vehicles_list_is_rejected_with_its_reason(change, message) -> None:
    with pytest.raises(ValueError, match=message):
        campaign_config_from_dict(two_vehicles(**change), NAMES)


def test_the_reduced_matrix_flies_both_bundled_vehicles() -> None:
    config = load_campaign_config(bundled_config_path('campaign_reduced.yaml'), NAMES)
    assert config.vehicle_names == ('girona500', 'bluerov2_heavy')
    specs = expand(config, ('recovery',), NAMES)
    for vehicle in config.vehicle_names:
        mine = [s for s in specs if s.vehicle_name == vehicle]
        # Every scenario class (fault type x start x condition) on each vehicle.
        assert len({s.scenario_class for s in mine}) == 16, vehicle


def test_thrusters_may_be_named_by_their_group() -> None:
    data = two_vehicles(vehicles=[
        {'vehicle': 'bluerov2_heavy.yaml', 'thrusters': ['vertical', 'h_front_port']}])
    config = campaign_config_from_dict(data, NAMES)
    names = [config.vehicle_thrusters[t] for t in config.thrusters]
    assert names == ['v_front_starboard', 'v_front_port', 'v_rear_starboard', 'v_rear_port',
                     'h_front_port']
    # Without a vehicle key the group is the bundled Girona 500's.
    plain = campaign_config_from_dict({k: v for k, v in two_vehicles().items()
                                       if k != 'vehicles'} | {'thrusters': ['horizontal']},
                                      NAMES)
    assert plain.thrusters == (0, 1, 4)
    with pytest.raises(ValueError, match='twice'):
        campaign_config_from_dict(two_vehicles(vehicles=[
            {'vehicle': 'bluerov2_heavy.yaml', 'thrusters': ['vertical', 'v_rear_port']}]),
            NAMES)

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

"""
The campaign runner: every scenario (one method, one seed) is one Dask task.

`campaign_client` gives a distributed.Client, either of an existing scheduler (`tcp://H:P`,
e.g. one started by dask-jobqueue on an HPC cluster or by dask-kubernetes) or of an in-process
LocalCluster with one single-threaded worker process per core, on 127.0.0.1 and without a
dashboard. `run_campaign` submits the scenarios not yet in the table, appends each row as its
task completes (as_completed), and goes on when a scenario raises (the error is its row).

Determinism: a task gets its scenario's fields (seed included) and nothing else, so its result
depends on them only, wherever and in whatever order it runs. A worker that dies takes its
running task with it; the scheduler runs it again elsewhere (distributed's
`allowed-failures`, 3 by default) and the client still sees one result per task, so each
scenario gets one row. A task that kills every worker it lands on ends as a KilledWorker error
row.

Workers import the flight by its dotted path, so they need this package installed in the same
version (on a cluster: the same environment image).
"""

from collections.abc import Callable, Iterator
from contextlib import contextmanager
import dataclasses
import functools
import importlib
import inspect
import json
import logging
import os
from pathlib import Path
import socket
import time
import traceback
from typing import TextIO

from auv_fault_recovery.campaign.progress import Progress
from auv_fault_recovery.campaign.results import as_bool, make_row, read_rows, ResultsTable, \
    TABLE_NAME

PLANS_NAME = 'plans.jsonl'
CONNECT_TIMEOUT_S = 60.0
LOOPBACK = '127.0.0.1'
ERROR_CHARS = 400
_FLIGHTS: dict = {}


def import_flight(path: str) -> tuple:
    """Return (module, function) of a 'package.module:function' path."""
    if path in _FLIGHTS:
        return _FLIGHTS[path]
    module_name, _, function_name = path.partition(':')
    if not module_name or not function_name:
        raise ValueError(f'flight must be module:function, got {path!r}')
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f'flight {path}: cannot import {module_name}: {error}') from None
    function = getattr(module, function_name, None)
    if not callable(function):
        raise ValueError(f'flight {path}: {module_name} has no function {function_name}')
    if not hasattr(module, 'FlightScenario'):
        raise ValueError(f'flight {path}: {module_name} has no FlightScenario')
    _FLIGHTS[path] = (module, function)
    return _FLIGHTS[path]


def flight_methods(path: str, wanted: tuple | None) -> tuple:
    """Return the methods to fly: `wanted`, checked against the flight's METHODS, or all."""
    module, _ = import_flight(path)
    available = tuple(getattr(module, 'METHODS', ()))
    if wanted is None:
        if not available:
            raise ValueError(f'flight {path}: no METHODS to take "all" from')
        return available
    unknown = [m for m in wanted if available and m not in available]
    if unknown:
        raise ValueError(f'flight {path} has no method {unknown} (it has {available})')
    return tuple(wanted)


def check_scenarios(specs, flight_path: str) -> None:
    """
    Build every distinct FlightScenario of `specs` here, before any is flown.

    A definition the flight refuses (a misspelt `detection`, a goal of one number) raises
    ValueError naming the scenario, instead of an error row for each of its flights.
    """
    module, _ = import_flight(flight_path)
    seen = set()
    for spec in specs:
        if spec.scenario in seen:
            continue
        seen.add(spec.scenario)
        try:
            module.FlightScenario(**spec.scenario_kwargs())
        except (TypeError, ValueError) as error:
            raise ValueError(f'scenario {spec.scenario_id}: {error}') from None


def flight_records_plans(path: str) -> bool:
    """Return whether the flight function takes record_plans (the plan export hook)."""
    _, function = import_flight(path)
    return 'record_plans' in inspect.signature(function).parameters


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return str(get_worker().address)
    except (ImportError, ValueError):
        return f'{socket.gethostname()}:{os.getpid()}'


def _error_text(error: BaseException) -> str:
    frames = traceback.extract_tb(error.__traceback__)
    where = f' (at {Path(frames[-1].filename).name}:{frames[-1].lineno})' if frames else ''
    text = f'{type(error).__name__}: {error}{where}'.replace('\n', ' ')
    return text[:ERROR_CHARS]


def _plan_data(plan) -> dict:
    """
    Return a flight's plan as plan library file data.

    A flight may return PlanRecords (anything with as_dict) or, to keep core/ free of this
    package, (RolloutSetup, theta, predicted final error m) tuples, converted here.
    """
    if hasattr(plan, 'as_dict'):
        return plan.as_dict()
    from auv_fault_recovery.core.planning import PlanRecord
    setup, theta, predicted = plan
    return PlanRecord.from_setup(setup, theta, predicted_final_error_m=predicted).as_dict()


@functools.lru_cache(maxsize=8)
def _vehicle(path: str):
    """Return a vehicle file's model, loaded once per worker process."""
    from auv_fault_recovery.core.model import load_vehicle_config
    return load_vehicle_config(path)


def run_task(task: dict, flight_path: str, record_plans: bool = False) -> dict:
    """
    Fly one scenario (on a worker) and return its result fields, plans and timing.

    Any exception of the flight becomes the `exception` field: the campaign goes on.
    """
    started = time.perf_counter()
    plans = []
    try:
        module, fly = import_flight(flight_path)
        scenario = module.FlightScenario(**task['scenario'])
        kwargs = {'record_plans': True} if record_plans else {}
        if task.get('vehicle'):
            kwargs['vehicle'] = _vehicle(task['vehicle'])
        result = fly(scenario, task['method'], dict(task['overrides']) or None, **kwargs)
        fields = result.as_row() if hasattr(result, 'as_row') else dataclasses.asdict(result)
        fields = dict(fields)
        fields.pop('plans', None)
        for plan in getattr(result, 'plans', None) or ():
            plans.append(_plan_data(plan))
    except Exception as error:  # noqa: B902 - a scenario that raises is a result, not a crash
        fields = {'method': task['method'], 'reached': False, 'feasible': None}
        plans, exception = [], _error_text(error)
    else:
        exception = ''
    return {'scenario_id': task['scenario_id'], 'result': fields, 'plans': plans,
            'exception': exception, 'task_s': time.perf_counter() - started,
            'worker': _worker_name()}


@contextmanager
def campaign_client(scheduler: str | None = None, workers: int | None = None,
                    timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator:
    """Yield a Client of `scheduler`, or of a LocalCluster of `workers` processes (loopback)."""
    from distributed import Client, LocalCluster
    if scheduler:
        with Client(scheduler, timeout=timeout_s) as client:
            yield client
        return
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f'workers must be >= 1, got {workers}')
    # One thread per worker process: the flights are CPU bound (numba, numpy), so processes,
    # not threads, use the cores; distributed also sets OMP/MKL/OpenBLAS threads to 1 in them.
    # No dashboard; the scheduler's HTTP endpoints (health, metrics) on a free loopback port.
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host=LOOPBACK, dashboard_address=None,
                      scheduler_kwargs={'dashboard_address': f'{LOOPBACK}:0'},
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def warm_up(client, flight_path: str) -> None:
    """Import the flight on every worker now (imports and JIT loading out of the timings)."""
    client.run(import_flight, flight_path)


@dataclasses.dataclass(frozen=True)
class CampaignOutcome:
    """What a campaign run ended with: its rows (grid order) and counts."""

    rows: tuple
    ran: int                  # scenarios flown in this run (the rest were resumed)
    wall_s: float

    @property
    def failed(self) -> int:
        """Return how many scenarios raised (their row holds an exception)."""
        return sum(1 for row in self.rows if row['exception'])

    @property
    def flown(self) -> tuple:
        """Return the rows of scenarios that ran without error and were feasible."""
        return tuple(row for row in self.rows
                     if not row['exception'] and row['feasible'] != 'false')

    @property
    def infeasible(self) -> int:
        """Return how many scenarios the flight marked infeasible: they are counted apart."""
        return sum(1 for row in self.rows
                   if not row['exception'] and row['feasible'] == 'false')

    @property
    def success(self) -> float:
        """Return the share of the feasible scenarios that did not raise and reached the goal."""
        flown = self.flown
        return sum(as_bool(row['reached']) for row in flown) / len(flown) if flown else 0.0

    def summary_line(self) -> str:
        """Return the campaign's last printed line."""
        return (f'CAMPAIGN scenarios={len(self.rows)} failed={self.failed} '
                f'success={self.success:.3f} wall_s={self.wall_s:.1f}')


def run_campaign(specs: list, flight_path: str, output: str | Path, client, *,
                 retry_errors: bool = False, record_plans: bool = False,
                 stream: TextIO | None = None,
                 on_row: Callable[[dict], None] | None = None) -> CampaignOutcome:
    """
    Fly the scenarios of `specs` not yet in output/results.csv on `client`; return all rows.

    retry_errors: also fly again the scenarios that raised (their row holds an exception).
    record_plans: ask the flight for the plans it computed and append them to
    output/plans.jsonl. on_row is called with each new row once it is written (the tests use
    it to kill a worker mid-campaign).
    """
    from distributed import as_completed
    started = time.monotonic()
    output = Path(output)
    table_path = output / TABLE_NAME
    wanted = {spec.scenario_id for spec in specs}
    if len(wanted) != len(specs):
        raise ValueError('campaign: scenario ids are not unique')
    earlier = {row['scenario_id']: row for row in read_rows(table_path)
               if row['scenario_id'] in wanted}
    done = {sid for sid, row in earlier.items() if not (retry_errors and row['exception'])}
    todo = [spec for spec in specs if spec.scenario_id not in done]
    progress = Progress(len(specs), resumed=len(done),
                        resumed_successes=sum(as_bool(earlier[s]['reached']) for s in done),
                        stream=stream)
    with ResultsTable(table_path) as table:
        futures = {client.submit(run_task, spec.to_task(), flight_path, record_plans,
                                 key=f'scenario-{spec.scenario_id}', pure=False): spec
                   for spec in todo}
        plans_stream = (output / PLANS_NAME).open('a') if record_plans else None
        try:
            for future in as_completed(list(futures)):
                spec = futures.pop(future)
                try:
                    # Waits when the result was lost with its worker after completing: the
                    # scheduler computes it again.
                    outcome = future.result()
                except Exception as error:  # noqa: B902 - lost to the cluster (KilledWorker)
                    outcome = {'result': {'method': spec.method, 'reached': False,
                                          'feasible': None},
                               'exception': _error_text(error), 'plans': [], 'task_s': 0.0,
                               'worker': ''}
                future.release()
                row = make_row(spec.table_fields(), outcome['result'], outcome['task_s'],
                               outcome['worker'], outcome['exception'])
                table.append(row)
                if plans_stream is not None:
                    for plan in outcome['plans']:
                        plans_stream.write(json.dumps({'scenario_id': spec.scenario_id,
                                                       'plan': plan}) + '\n')
                    plans_stream.flush()
                progress.update(as_bool(row['reached']), bool(row['exception']))
                if on_row is not None:
                    on_row(row)
        finally:
            if plans_stream is not None:
                plans_stream.close()
            progress.finish()
    order = {spec.scenario_id: k for k, spec in enumerate(specs)}
    rows = sorted((row for row in read_rows(table_path) if row['scenario_id'] in wanted),
                  key=lambda row: order[row['scenario_id']])
    return CampaignOutcome(rows=tuple(rows), ran=len(todo), wall_s=time.monotonic() - started)


def read_plans(output: str | Path, scenario_ids: set | None = None) -> list:
    """Return the plans of output/plans.jsonl as (scenario_id, plan dict), in file order."""
    path = Path(output) / PLANS_NAME
    if not path.exists():
        return []
    plans = []
    for line in path.read_text().splitlines():
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue                          # a torn last line
        if scenario_ids is None or item['scenario_id'] in scenario_ids:
            plans.append((item['scenario_id'], item['plan']))
    return plans

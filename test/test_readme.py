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

"""The README's parameter reference is the one the nodes declare, and its figures exist."""

import re

from auv_fault_recovery import parameter_reference
import pytest
from repo_paths import REPO_ROOT


@pytest.mark.ros
def test_readme_parameter_reference_matches_the_nodes() -> None:
    readme = (REPO_ROOT / 'README.md').read_text()
    begin = readme.index(parameter_reference.BEGIN)
    end = readme.index(parameter_reference.END) + len(parameter_reference.END)
    assert readme[begin:end] == parameter_reference.reference_markdown(), (
        'README.md is out of date: paste `python -m auv_fault_recovery.parameter_reference`')


def test_readme_images_exist() -> None:
    readme = (REPO_ROOT / 'README.md').read_text()
    images = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', readme)
    assert images
    assert [image for image in images if not (REPO_ROOT / image).is_file()] == []

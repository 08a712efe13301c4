"""`docker-compose run --rm <service> pytest tests/<service>` runs that service's tests in its image."""

from __future__ import annotations

import pytest

from tests.compose.conftest import COLD_BUILD_TIMEOUT_S

pytestmark = [pytest.mark.compose, pytest.mark.timeout(COLD_BUILD_TIMEOUT_S)]


def test_a_service_folder_passes_inside_the_image(compose):
    result = compose.run("run", "--rm", "localization", "pytest", "tests/localization", "-q", "-p", "no:cacheprovider", timeout=600)
    tail = result.stdout.strip().splitlines()[-1]
    assert " passed" in tail and "failed" not in tail and "error" not in tail, result.stdout[-2000:]

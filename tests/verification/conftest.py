import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # thermal_helpers (tests/ has no packages)

#!/usr/bin/env bash
# Re-creates every sample log of this folder (run from the project root; takes a few seconds).
set -euo pipefail
common=(--aircraft B747 --seconds 60 --imu-rate 50 --air-rate 25 --seed 1)
fault-injector simulate "${common[@]}" --scenario table1-1 --out logs/b747_table1-1.tlog
fault-injector simulate "${common[@]}" --scenario table1-2 --out logs/b747_table1-2.tlog
fault-injector simulate "${common[@]}" --scenario table1-3 --out logs/b747_table1-3.tlog
fault-injector simulate "${common[@]}" --scenario table1-4 --out logs/b747_table1-4.tlog
fault-injector simulate "${common[@]}" --scenario none --manoeuvre pitch --out logs/b747_pitch_nofault.tlog
fault-injector simulate "${common[@]}" --scenario perpignan --manoeuvre pitch --fault-at 5 --out logs/b747_perpignan_pitch.tlog

# GPU batches (benchmarks/device/README.md): each step bounded by timeout so that the later ones run.
# Usage: bash benchmarks/device/gpu_batches.sh [STEP ...]   (steps 1-9, default 1-4; one call is 600 s at most: "8 9" fits)
set -x
export PYTHONUNBUFFERED=1
STEPS=${*:-1 2 3 4}
mkdir -p /tmp/cas && tar xJf .casadi_slim/casadi_slim.tar.xz -C /tmp/cas
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/cas:/tmp/site:$PWD JAXGRASP_CACHE_DIR=/tmp/jgcache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; nproc; git log --oneline | head -1
python3 -c "import jax, casadi; print(jax.__version__, casadi.__version__, jax.devices())"
T="python3 benchmarks/solver_throughput.py --N 100 --points 4 --batches 4096 --mu 0.3:0.7 --linear-solver cyclic"
for s in $STEPS; do case $s in
1) timeout 200 $T --slots 2048 --ipopt 8 --out $OUT/thr_mu_slots2048.json 2>&1 | tee $OUT/log1.txt ;;
2) timeout 420 $T --paths random:16 --seed 0 --slots 2048 --ipopt 4 --out $OUT/thr_heldout_slots2048.json 2>&1 | tee $OUT/log2.txt ;;
3) timeout 100 $T --ipopt 0 --out $OUT/thr_mu_lockstep.json 2>&1 | tee $OUT/log3.txt ;;
4) timeout 150 python3 benchmarks/sensitivity.py --gpu-batch 1024 --N 100 --points 4 --out $OUT/sensitivity_batch 2>&1 | tee $OUT/log4.txt ;;
5) timeout 300 $T --paths random:16 --seed 0 --slots 4096 --ipopt 0 --out $OUT/thr_heldout_slots4096.json 2>&1 | tee $OUT/log5.txt ;;
6) timeout 160 $T --slots 4096 --ipopt 8 --out $OUT/thr_mu_slots4096.json 2>&1 | tee $OUT/log6.txt ;;
8) timeout ${T8:-250} $T --slots 2048 --ipopt 8 --cfg "${CFG8:-linear_solver=cyclic-unrolled,factor_attempts=1,factor_growth=100;linear_solver=cyclic-unrolled,floor_drop=false}" --out $OUT/thr_mu_slots2048_variants.json 2>&1 | tee $OUT/log8.txt ;;
9) timeout ${T9:-320} $T --paths random:16 --seed 0 --slots 2048 --ipopt 4 --cfg "${CFG9:-linear_solver=cyclic-unrolled,factor_attempts=1,factor_growth=100;linear_solver=cyclic-unrolled,factor_attempts=1,factor_growth=100,floor_drop=false}" --out $OUT/thr_heldout_slots2048_variants.json 2>&1 | tee $OUT/log9.txt ;;
7) timeout 130 python3 benchmarks/newton_step_profile.py --batch 4096 --N 100 --points 4 --out $OUT/newton_step_profile_4096.json 2>&1 | tee $OUT/log7.txt ;;
esac; done

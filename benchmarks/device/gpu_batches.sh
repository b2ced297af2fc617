# GPU batches (benchmarks/device/README.md): each step bounded by timeout so that the later ones run
set -x
export PYTHONUNBUFFERED=1
mkdir -p /tmp/cas && tar xJf .casadi_slim/casadi_slim.tar.xz -C /tmp/cas
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/cas:/tmp/site:$PWD JAXGRASP_CACHE_DIR=/tmp/jgcache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv; nproc; git log --oneline | head -1
python3 -c "import jax, casadi; print(jax.__version__, casadi.__version__, jax.devices())"
T="python3 benchmarks/solver_throughput.py --N 100 --points 4 --batches 4096 --mu 0.3:0.7 --linear-solver cyclic"
timeout 200 $T --slots 2048 --ipopt 8 --out $OUT/thr_mu_slots2048.json 2>&1 | tee $OUT/log1.txt
timeout 240 $T --paths random:16 --seed 0 --slots 2048 --ipopt 4 --out $OUT/thr_heldout_slots2048.json 2>&1 | tee $OUT/log2.txt
timeout 100 $T --ipopt 0 --out $OUT/thr_mu_lockstep.json 2>&1 | tee $OUT/log3.txt
timeout 150 python3 benchmarks/sensitivity.py --gpu-batch 1024 --N 100 --points 4 --out $OUT/sensitivity_batch 2>&1 | tee $OUT/log4.txt


import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("ISAC_TEST_PATIENCE", "3")

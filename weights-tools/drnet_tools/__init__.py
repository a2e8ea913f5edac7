"""The Python side of drnet-wgpu: the PyTorch reference StereoDRNet and the tools around it.

Modules (the scripts one level up are thin command lines over them):

* ``stereodrnet``  the reference model: config, network, ``infer``, ``weight_names``
* ``stio``         deterministic safetensors writer
* ``export``       checkpoint / state_dict -> weight file, and back (``load_safetensors``)
* ``golden``       the golden test files of the Rust engine
* ``flops``        multiply-accumulates per layer
* ``synth``        synthetic stereo scenes (training and test data), the seed ranges
* ``datasets``     real datasets (SceneFlow, KITTI, Middlebury), the Motorcycle and Aloe pairs, PFM
* ``metrics``      EPE, bad-k, D1, the region and plane-phase breakdowns (numpy; one implementation)
* ``engine_ops``   what the engine does around the network (``--scale``, ``--subpixel``, ``--median``)
* ``evaluation``   scoring weight files and SGBM on the test sets
* ``training``     losses, data streams, validation and the training loop
* ``runlog``       reading a training run's logs (learning curve, recipe)
* ``card``         the model card (``card_template.md`` holds its prose)
"""
import os

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
"""The repository's root folder (samples/, weights/, tests/data/, docs/)."""

"""Build script of the lander_guidance ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'lander_guidance'


def _model_files():
    """Shipped networks: models/<problem>/* installed to share/lander_guidance/models/<problem>/."""
    entries = {}
    for path in sorted(glob('models/*/*')):
        folder = path.rsplit('/', 1)[0]
        entries.setdefault(folder, []).append(path)
    return [(f'share/{PACKAGE}/{folder}', files) for folder, files in entries.items()]


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),  # parameter files of the nodes
        (f'share/{PACKAGE}/config/flight', sorted(glob('config/flight/*.yaml'))),  # the DNN's flight options
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
        *_model_files(),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='lander_guidance developers',
    maintainer_email='lander-guidance@example.org',
    description='Real-time optimal landing guidance by deep neural networks.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_node = lander_sim.sim_node:main',
            'dnn_node = lander_guidance.nodes.dnn_node:main',
            'zem_zev_node = lander_guidance.nodes.dnn_node:main_zem_zev',
            'mpc_node = lander_guidance.nodes.dnn_node:main_mpc',
            'convex_node = lander_guidance.nodes.dnn_node:main_convex',
            'recorder_node = lander_guidance.nodes.recorder_node:main',
            'link_node = lander_guidance.nodes.link_node:main',  # a lossy relay (docs/links.md)
            'lander = lander_guidance.cli:main',
        ],
    },
)

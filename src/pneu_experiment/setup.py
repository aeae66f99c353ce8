from setuptools import find_packages, setup

package_name = 'pneu_experiment'

setup(
    name=package_name,
    version='0.3.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest on test/ only for packages that declare it as a test dependency.
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='pneu-rig team',
    maintainer_email='pneu-rig@example.org',
    description='The experiment node: runs a design on the rig, records and judges it.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'experiment = pneu_experiment.node:main',
            # Old names, kept for one release (0.3): each says where the tool now lives.
            'analyze = pneu_experiment.aliases:analyze',
            'batch = pneu_experiment.aliases:batch',
            'calibrate = pneu_experiment.aliases:calibrate',
            'check_driver = pneu_experiment.aliases:check_driver',
        ],
    },
)

from setuptools import find_packages, setup

package_name = 'pneu_offline'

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
    description='The offline uses of the plant model.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'batch = pneu_offline.batch:main',
            'sweep = pneu_offline.sweep.cli:main',
            'calibrate = pneu_offline.calibration.cli:main',
        ],
    },
)

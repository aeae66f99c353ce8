from glob import glob

from setuptools import find_packages, setup

package_name = 'pneu_bringup'

setup(
    name=package_name,
    version='0.3.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.xml')),
    ],
    install_requires=['setuptools'],
    entry_points={
        'console_scripts': [
            'emulated_rig = pneu_bringup.emulated_rig:main',
        ],
    },
    # colcon test runs pytest on test/ only for packages that declare it as a test dependency.
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='pneu-rig team',
    maintainer_email='pneu-rig@example.org',
    description="The rig's node graph.",
    license='Apache-2.0',
)

from setuptools import find_packages, setup

package_name = 'pneu_contract'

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
    description='The rig driver contract, the driver double and check_driver.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'check_driver = pneu_contract.check_driver:main',
            'driver_double = pneu_contract.testing.driver_double:main',
        ],
    },
)
